"""The rclpy nodes, one per module, each thin: declare parameters, wire topics, call the core.

``lidar`` (TFmini S), ``controller``, ``motor``, ``sim``, ``setpoint``, ``recorder`` are
console scripts (setup.cfg); ``replay`` is the node ``blimp-snn replay`` creates. Shared
node plumbing (QoS from the contract, parameters, diagnostics, main) is
:mod:`blimp_snn_ros.common`.

Signals during start-up: a console script imports its node module (rclpy, numpy, the
messages: about 0.3 s) before ``main`` runs, and ``common.run`` installs its stop flag only
then. A SIGINT in that window gave a KeyboardInterrupt traceback, a SIGTERM rc -15. So this
package, the first code of ours a node's script imports, arms a handler that exits 0 at
once (nothing has started: no ROS, no output, no file); ``common.run`` replaces it with its
stop flag in one ``signal.signal`` call and restores the handlers from before it. Only in
a node's console script: a process that merely imports a node (a test, ``blimp-snn``)
keeps its own handlers. Before this package, Python's own start-up (~60 ms) is
uncovered, except for nodes a conductor starts: they start with the signals blocked
(``graph.conductor.start_node``), and this package unblocks them.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Any

NODE_SCRIPTS = frozenset({"lidar", "controller", "motor", "sim", "setpoint", "recorder"})
"""The console scripts (setup.cfg) whose start-up signals exit 0."""
_ORIGINAL: dict[int, Any] = {}
"""Signal -> the handler before the start-up one (while it is armed)."""


def _exit_quietly(signum: int, frame: Any) -> None:
    """Start-up SIGINT/SIGTERM: nothing to stop or zero yet, so leave at once, exit 0."""
    os._exit(0)


def arm_early_exit() -> bool:
    """Arm the start-up handler if this process is a node's console script; whether it did."""
    main = sys.modules.get("__main__")
    script = os.path.basename(getattr(main, "__file__", None) or "").removesuffix(".exe")
    if script not in NODE_SCRIPTS or threading.current_thread() is not threading.main_thread():
        return False
    for s in (signal.SIGINT, signal.SIGTERM):
        if s not in _ORIGINAL:
            _ORIGINAL[s] = signal.signal(s, _exit_quietly)
    # A conductor starts its nodes with these blocked (graph.conductor.start_node), to cover
    # Python's own start-up; from here on they are ours. A signal pending since is
    # delivered now and exits 0.
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    return True


def early_exit_original(signum: int, handler: Any) -> Any:
    """``handler`` (one just replaced), or, if it was the start-up one, the one before it.

    ``common.run`` calls this with what ``signal.signal`` returned when it installed its
    stop flag, so that its restore goes back to the process's own handler.
    """
    if handler is _exit_quietly:
        return _ORIGINAL.pop(signum, signal.SIG_DFL)
    return handler


arm_early_exit()
