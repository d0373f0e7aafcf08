"""Signals while a console script of ours is still importing: leave quietly, no traceback.

A console script imports its module (rclpy, numpy, torch, the messages: 0.3-1 s) before
its ``main`` runs, and a SIGINT in that window gave a KeyboardInterrupt traceback (exit 1
or -2), a SIGTERM exit -15. This module is the first code of ours any of them imports
(``blimp_snn_ros/__init__.py`` calls :func:`arm`), and it installs a handler that leaves
at once:

* a node's script (``lidar``, ``controller``, ...) exits 0, as a node stopped by a signal
  does (nothing has started: no ROS, no output, no file); ``common.run`` replaces the
  handler with its stop flag in one ``signal.signal`` call and restores, through
  :func:`original`, the handlers from before it;
* ``blimp-snn`` exits 128 + the signal (130 for Ctrl-C, 143 for SIGTERM) with one line on
  stderr; its ``main`` calls :func:`disarm` first, so the commands get the handlers from
  before back (Python's KeyboardInterrupt, which ``main`` turns into one line and 130
  while a command still loads torch or rclpy; ``train`` and the conductor then install
  their own, which must not save and later restore this one).

Only in those scripts: ``__main__``'s file must bear one of their names and sit beside
both ``blimp-snn`` and ``controller``, as every install puts them (pip: the environment's
``bin/``; colcon: ``lib/blimp_snn_ros/``). A process that merely imports the package (a
test, a user's program, a user's own script called ``sim``) keeps its own handlers.

Before this module, Python's own start-up (site, the editable install's finder: the first
~60 ms) is uncovered, except for the nodes a conductor starts: they start with both
signals blocked (``graph.conductor.start_node``), and :func:`arm` unblocks them once the
handler is in (``common.run`` unblocks them too, as a backstop).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

NODE_SCRIPTS = frozenset({"lidar", "controller", "motor", "sim", "setpoint", "recorder"})
"""The nodes' console scripts (setup.cfg): a start-up signal exits 0."""
CLI_SCRIPTS = frozenset({"blimp-snn"})
"""The command line's console script: a start-up signal exits 128 + the signal."""
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_ORIGINAL: dict[int, Any] = {}
"""Signal -> the handler before the start-up one (while it is armed)."""


def _exit_node(signum: int, frame: Any) -> None:
    """A node's start-up SIGINT/SIGTERM: nothing to stop or zero yet, so exit 0 at once."""
    os._exit(0)


def _exit_cli(signum: int, frame: Any) -> None:
    """``blimp-snn``'s start-up SIGINT/SIGTERM: nothing done yet; say so and exit 128 + sig
    (130 for SIGINT, 143 for SIGTERM). A closed or broken stderr must not keep it alive."""
    try:
        os.write(2, f"blimp-snn: {signal.Signals(signum).name} while starting; nothing done\n"
                 .encode())  # fmt: skip
    except OSError:
        pass
    os._exit(128 + signum)


def script_name() -> str:
    """The running console script's name, "" unless it is one of ours (see the module)."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None) or ""
    folder, name = os.path.split(path)
    name = name.removesuffix(".exe")
    if name not in NODE_SCRIPTS | CLI_SCRIPTS:
        return ""
    for sibling in ("blimp-snn", "controller"):
        if not any(os.path.exists(os.path.join(folder, sibling + ext)) for ext in ("", ".exe")):
            return ""
    return name


def arm() -> bool:
    """Arm the start-up handler if this process is one of our console scripts; whether it did."""
    script = script_name()
    if not script or threading.current_thread() is not threading.main_thread():
        return False
    handler = _exit_node if script in NODE_SCRIPTS else _exit_cli
    for s in STOP_SIGNALS:
        if s not in _ORIGINAL:
            _ORIGINAL[s] = signal.signal(s, handler)
    # A conductor starts its nodes with these blocked (graph.conductor.start_node), to cover
    # Python's own start-up; from here on they are ours. A signal pending since is
    # delivered now and exits.
    unblock()
    return True


def unblock() -> None:
    """Unblock SIGINT/SIGTERM in this thread (where the platform has signal masks)."""
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, set(STOP_SIGNALS))


@contextlib.contextmanager
def held() -> Iterator[None]:
    """SIGINT/SIGTERM blocked in this thread for the block, the mask restored after it;
    a process forked inside inherits the block (``graph.conductor.start_node``)."""
    if not hasattr(signal, "pthread_sigmask"):  # (no signal masks on this platform)
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, set(STOP_SIGNALS))
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def original(signum: int, handler: Any) -> Any:
    """``handler`` (one just replaced), or, if it was the start-up one, the one before it.

    ``common.run`` calls this with what ``signal.signal`` returned when it installed its
    stop flag, so that its restore goes back to the process's own handler.
    """
    if handler in (_exit_node, _exit_cli):
        return _ORIGINAL.pop(signum, signal.SIG_DFL)
    return handler


def disarm() -> None:
    """Put back the handlers from before :func:`arm` (``blimp-snn``'s main, once imported)."""
    for s in STOP_SIGNALS:
        if s in _ORIGINAL and signal.getsignal(s) in (_exit_node, _exit_cli):
            old = _ORIGINAL.pop(s)
            signal.signal(s, old if old is not None else signal.SIG_DFL)  # (None: set in C)
