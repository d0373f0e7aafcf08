"""One conductor for a graph of node processes: start, wait until matched, unpause, fly, stop.

``blimp-snn sim`` starts the node processes itself (:meth:`Conductor.start`); ``check
--live`` conducts nodes that compose (or a test) started; ``blimp-snn replay`` needs only
the context and the signal handling. All three share this class, so the readiness rule
(every node up, every closed-loop topic of :mod:`blimp_snn_core.records.contract` matched),
the unpause, the stall watch and the stop are written once.

Signals: SIGINT and SIGTERM are taken over while the conductor is open, and the handler
only records the signal; the conductor's loops call :meth:`Conductor.check`, which raises
:class:`Interrupted` between callbacks. Raising from the handler itself could fire inside
the conversion of a message being taken (rclpy then raises RuntimeError instead), and
SIGINT must work even where it was ignored at start-up (a background job of a
non-interactive shell inherits SIG_IGN, and Python then never raises KeyboardInterrupt).
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.records.contract import CLOCK, loop_endpoints
from blimp_snn_ros import startup

STOP_TIMEOUT_S = 15.0
"""Wall seconds the children get to exit after SIGINT before they are killed."""
STALL_S = 20.0
"""Wall seconds without /clock advancing before a run is given up."""
LIVENESS_PERIOD_S = 2.0
"""How often (wall s) a running graph is checked for nodes that left it."""
FLY_POLL_S = 0.05
"""Wall s between the looks at /clock while flying. The conductor only watches: spinning
on every /clock (the loop's tick rate, 300 a second in lockstep at 30x) took a quarter of
a core on the 2-core machine, CPU the loop itself needed (docs/benchmarks.md)."""
LOOK_S = 0.001
"""The spin's timeout at each look while flying (see :meth:`Conductor.fly`)."""


def start_node(argv: list[str], **popen: Any) -> subprocess.Popen:
    """Start a node's console script with SIGINT/SIGTERM held until the node can take them.

    For our node scripts only: another program started this way would keep the two
    signals blocked.

    Why: Python's own start-up (site, the editable install's finder, the first imports:
    the first ~60 ms) runs before any code of ours, and a Ctrl-C there (it reaches the whole
    process group, children included) gave a KeyboardInterrupt traceback and exit 1 or -2.
    The signals are blocked in this thread around the fork, so the child inherits the
    block; :func:`blimp_snn_ros.startup.arm` unblocks them once its start-up
    handler is in, and a signal that came meanwhile is delivered then: exit 0, quietly.
    This process gets its own pending signals when the mask is restored.
    """
    with startup.held():
        return subprocess.Popen(argv, **popen)


class Interrupted(Exception):
    """SIGINT or SIGTERM while the conductor runs."""


def child_env(domain_id: int) -> dict[str, str]:
    """The full environment (the ROS wheels need LD_LIBRARY_PATH) plus isolation."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


class Conductor:
    """A private rclpy context with a helper node, the signal flag, and the child processes.

    Use as a context manager; leaving it stops the children (SIGINT, then kill), shuts the
    context down and gives the signals back.
    """

    def __init__(
        self, name: str = "conductor", *, domain_id: int | None = None,
        args: list[str] | None = None, error: Callable[[str, str], Exception] | None = None,
    ) -> None:  # fmt: skip
        self.name, self.domain_id, self.args = name, domain_id, args
        self._error = error or (lambda source, problem: ConfigError(source, None, problem))
        self.stopped: list[int] = []
        self.children: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, IO[str]] = {}
        self.log_dir: Path | None = None
        self.sim_time_s = 0.0
        self._clock_wall = time.monotonic()
        self._node: Any = None
        self._old: dict[int, Any] = {}

    # -- lifetime ----------------------------------------------------------------------------

    def __enter__(self) -> Conductor:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from blimp_snn_ros.domain import domain_id_problem

        problem = domain_id_problem(str(self.domain_id) if self.domain_id is not None
                                    else os.environ.get("ROS_DOMAIN_ID", ""))  # fmt: skip
        if problem:  # (Fast DDS would end this process with exit 1 at the first node)
            raise self._error("ROS_DOMAIN_ID", problem)
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._on_signal)
        self.context = rclpy.Context()
        try:
            rclpy.init(args=self.args, context=self.context, domain_id=self.domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)  # fmt: skip
        except Exception as exc:  # RCLError, RCLInvalidROSArgsError, ... (a bad --ros-args)
            from blimp_snn_ros.common import rcl_message, ros_args_text

            self._restore()
            raise self._error("ROS arguments", f"{ros_args_text(self.args or [])}: "
                              f"{rcl_message(exc)}") from None  # fmt: skip
        except BaseException:
            self._restore()
            raise
        self.executor = SingleThreadedExecutor(context=self.context)
        return self

    def __exit__(self, *exc: object) -> None:
        import rclpy

        try:
            self.stop()
        finally:
            self.executor.shutdown()
            if self._node is not None:
                self._node.destroy_node()
            rclpy.try_shutdown(context=self.context)
            for f in self.logs.values():
                f.close()
            self._restore()

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.stopped.append(signum)  # only record: see the module doc

    def _restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        self._old.clear()

    def check(self) -> None:
        """Raise :class:`Interrupted` once SIGINT or SIGTERM arrived."""
        if self.stopped:
            raise Interrupted

    @property
    def node(self) -> Any:
        """The helper node (created on first use): graph queries, /clock, the unpause."""
        if self._node is None:
            import rclpy
            from rclpy.qos import QoSProfile, ReliabilityPolicy
            from rosgraph_msgs.msg import Clock

            self._node = rclpy.create_node(self.name, context=self.context)
            # As rclpy's own use_sim_time does: only the latest time matters, and a reliable
            # reader would make the simulator resend its 100 Hz clock to a busy conductor.
            latest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
            self._node.create_subscription(Clock, CLOCK, self._on_clock, latest)
            self.executor.add_node(self._node)
        return self._node

    def _on_clock(self, msg: Any) -> None:
        t = msg.clock.sec + msg.clock.nanosec * 1e-9
        if t > self.sim_time_s:
            self.sim_time_s, self._clock_wall = t, time.monotonic()

    def spin(self, timeout_s: float = 0.05) -> None:
        """One executor slice, then :meth:`check`."""
        self.executor.spin_once(timeout_sec=timeout_s)
        self.check()

    # -- the children ------------------------------------------------------------------------

    def start(self, commands: dict[str, list[str]], env: dict[str, str], log_dir: Path) -> None:
        """Start one process per node; each writes ``<log_dir>/<name>.log``."""
        self.node  # noqa: B018 - discovery starts before the children, so it sees them all
        self.log_dir = log_dir
        for name, argv in commands.items():
            self.logs[name] = open(log_dir / f"{name}.log", "w")  # closed by __exit__
            self.children[name] = start_node(
                argv, env=env, stdout=self.logs[name], stderr=subprocess.STDOUT
            )

    def _dead_child(self, when: str) -> None:
        dead = [n for n, p in self.children.items() if p.poll() is not None]
        if dead:
            log = self.log_dir / f"{dead[0]}.log" if self.log_dir else "its log"
            raise self._error(dead[0], f"node exited {when} (code "
                              f"{self.children[dead[0]].returncode}); see {log}")  # fmt: skip

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """SIGINT every child (clean shutdown: zero thrust, finalised MCAP); kill stragglers."""
        for p in self.children.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout_s
        for p in self.children.values():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    # -- the run -----------------------------------------------------------------------------

    def wait_ready(self, nodes: Iterable[str], *, timeout_s: float, settle_s: float = 0.0) -> None:
        """Until every node is in the graph and every loop topic has its endpoints.

        The counts come from the contract (:func:`~blimp_snn_core.records.contract.
        loop_endpoints` of ``nodes``). ``settle_s``: wall seconds to spin on afterwards, so
        endpoints that were just discovered also match (nodes in other containers).
        """
        names = set(nodes)
        need_pubs, need_subs = loop_endpoints(names)
        node = self.node
        deadline = time.monotonic() + timeout_s
        while True:
            self.spin(0.1)
            self._dead_child("during start-up")
            seen = set(node.get_node_names())
            pubs = {t: node.count_publishers(t) for t in need_pubs}
            subs = {t: node.count_subscribers(t) for t in need_subs}
            if (names <= seen and all(pubs[t] >= k for t, k in need_pubs.items())
                    and all(subs[t] >= k for t, k in need_subs.items())):  # fmt: skip
                break
            if time.monotonic() > deadline:
                missing = sorted(names - seen)
                raise self._error(
                    "start-up",
                    f"not ready after {timeout_s:g} s: "
                    + (f"nodes missing: {', '.join(missing)}" if missing else
                       f"topics not matched (publishers {pubs}, subscribers {subs})"),
                )  # fmt: skip
        end = time.monotonic() + settle_s
        while time.monotonic() < end:
            self.spin(0.05)

    def unpause(self, sim: str = "sim", timeout_s: float = 10.0) -> None:
        """Set the simulator's ``paused`` parameter to false; raise if it does not accept."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        fut = AsyncParameterClient(self.node, sim).set_parameters(
            [Parameter("paused", value=False)]
        )
        deadline = time.monotonic() + timeout_s
        while not fut.done() and time.monotonic() < deadline:
            self.spin(0.05)
        if not fut.done() or not all(r.successful for r in fut.result().results):
            raise self._error(sim, "the simulator did not accept the unpause (paused)")
        self._clock_wall = time.monotonic()

    def fly(
        self, until_s: float, *, timeout_s: float, watch: Iterable[str] = (),
        progress: Callable[[float], None] | None = None,
    ) -> None:  # fmt: skip
        """Spin until simulated time (the /clock) reaches ``until_s``.

        Raises when a child exits, a ``watch`` node leaves the graph, /clock stalls for
        :data:`STALL_S`, or ``timeout_s`` wall seconds pass; :class:`Interrupted` on a
        signal. ``progress`` is called with the simulated time on every slice.
        """
        names = set(watch)
        deadline = time.monotonic() + timeout_s
        next_look = time.monotonic() + LIVENESS_PERIOD_S
        while self.sim_time_s < until_s:
            # Sleep, then take what came: the /clock reader keeps only the latest (depth 1).
            # A positive timeout: rclpy resumes its cached wait after a spin_once(0.0) that
            # took a callback, and that wait ends at once, so every other look took nothing.
            time.sleep(FLY_POLL_S)
            self.spin(LOOK_S)
            self._dead_child("early")
            now = time.monotonic()
            if now - self._clock_wall > STALL_S:
                raise self._error("sim", f"simulated time stopped at {self.sim_time_s:.1f} s "
                                  f"of {until_s:g} s")  # fmt: skip
            if now > deadline:
                raise self._error("sim", f"simulated time reached only {self.sim_time_s:.1f} s"
                                  f" of {until_s:g} s in the time allowed")  # fmt: skip
            if names and now > next_look:
                gone = names - set(self.node.get_node_names())
                if gone:
                    raise self._error(sorted(gone)[0],
                                      "node left the graph during the run (crashed?)")
                next_look = now + LIVENESS_PERIOD_S
            if progress is not None:
                progress(self.sim_time_s)
