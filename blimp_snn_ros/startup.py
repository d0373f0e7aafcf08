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
* ``blimp-snn`` exits 128 + the signal (130 for Ctrl-C, as its commands do when
  interrupted later) with one line on stderr; its ``main`` calls :func:`disarm` first, so
  the commands get Python's own handling back (KeyboardInterrupt: ``train`` saves its
  controller on Ctrl-C).

Only in those scripts: a process that merely imports the package (a test, a user's
program) keeps its own handlers. Before this module, Python's own start-up (site, the
editable install's finder: the first ~60 ms) is uncovered, except for the nodes a
conductor starts: they start with both signals blocked (``graph.conductor.start_node``),
and :func:`arm` unblocks them once the handler is in.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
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
    """``blimp-snn``'s start-up SIGINT/SIGTERM: nothing done yet; say so and exit 128 + sig."""
    os.write(2, f"blimp-snn: {signal.Signals(signum).name} while starting; nothing done\n"
             .encode())  # fmt: skip
    os._exit(128 + signum)


def script_name() -> str:
    """The running console script's name ("" when ``__main__`` is not a file)."""
    main = sys.modules.get("__main__")
    return os.path.basename(getattr(main, "__file__", None) or "").removesuffix(".exe")


def arm() -> bool:
    """Arm the start-up handler if this process is one of our console scripts; whether it did."""
    script = script_name()
    if threading.current_thread() is not threading.main_thread():
        return False
    if script in NODE_SCRIPTS:
        handler = _exit_node
    elif script in CLI_SCRIPTS:
        handler = _exit_cli
    else:
        return False
    for s in STOP_SIGNALS:
        if s not in _ORIGINAL:
            _ORIGINAL[s] = signal.signal(s, handler)
    # A conductor starts its nodes with these blocked (graph.conductor.start_node), to cover
    # Python's own start-up; from here on they are ours. A signal pending since is
    # delivered now and exits.
    signal.pthread_sigmask(signal.SIG_UNBLOCK, set(STOP_SIGNALS))
    return True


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
            signal.signal(s, _ORIGINAL.pop(s))
