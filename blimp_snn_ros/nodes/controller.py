"""The ``controller`` node: range + altitude setpoint -> motor command at 10 Hz.

The control law is :func:`blimp_snn_core.controllers.build_controller` (modes ``pid``,
``pd``, ``snn_pd``, ``pd_snn_i``, ``snn_full``); this node only wires it to ROS. The tick
is a timer on the node clock, so with ``use_sim_time`` it follows the simulator's /clock.
Its period is the gains file's ``dt_s`` (0.1 s), the rate the SNN files were trained for.

Input rule (never a stale command): :class:`blimp_snn_core.gate.InputGate`, the one
definition offline analysis uses too. A refused tick (no range yet, a stale or invalid
range, no valid setpoint) publishes 0 V and nothing else and does not step the controller;
after a fault of ``reset_after_s`` or more the controller is reset before its next step.
Every refused tick counts in the WARN diagnostic.

``pd_file`` and ``i_file`` are validated whenever set (at start and at run time), also when
the mode does not use them. Run-time change of ``mode``, ``pd_file``, ``i_file`` or
``gains_file``: the on-set callback
builds the new controller (an unknown mode or a bad file refuses the change with the
error as the reason, the old controller keeps flying); the post-set callback swaps it in.
The new controller starts from reset state. A gains file with another ``dt_s`` is refused.
Any other failure while building (a file the loaders did not foresee, a bug) refuses the
change too, naming the parameters: a parameter change never takes a flying node down.

Stop: :meth:`ControllerNode.close` (``common.run`` calls it on SIGINT/SIGTERM, before the
context goes down) publishes 0 V on ``motor_command`` and waits (bounded) until the
subscribers have it, so the motor does not hold the last thrust until its watchdog trips.
"""

from __future__ import annotations

import hashlib
from typing import Any

from rclpy._rclpy_pybind11 import RCLError
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Range
from std_msgs.msg import Float64

from blimp_snn_core.control import Controller
from blimp_snn_core.controllers import MODES, build_controller, load_net
from blimp_snn_core.errors import BlimpSnnError, ConfigError
from blimp_snn_core.gate import MAX_RANGE_M, MIN_RANGE_M, RESET_AFTER_S, STALE_TIMEOUT_S, InputGate
from blimp_snn_core.inputs import read_file_bytes
from blimp_snn_core.pid import load_pid_gains
from blimp_snn_ros.common import (
    COMMAND_QOS,
    COMMAND_TOPIC,
    ERROR_TOPIC,
    OK,
    RANGE_TOPIC,
    SENSOR_QOS,
    SETPOINT_QOS,
    SETPOINT_TOPIC,
    TERM_TOPIC,
    WARN,
    Diagnostics,
    QosWatch,
    accept,
    add_parameter_callbacks,
    declare,
    elapsed_s,
    named_file,
    refuse,
    refuse_unexpected,
    run,
)
from blimp_snn_ros.timers import Ticker

BUILD_PARAMS = ("mode", "pd_file", "i_file", "gains_file")
GATE_PARAMS = ("stale_timeout_s", "reset_after_s", "min_range_m", "max_range_m")
CACHED = (*BUILD_PARAMS, *GATE_PARAMS)
CLOSE_ACK_TIMEOUT_S = 1.0
"""How long close() waits for the subscribers to acknowledge the last 0 V command."""


def make_controller(mode: str, pd_file: str, i_file: str, gains_file: str) -> Controller:
    """The core controller for these parameter values ("" = the shipped file).

    A ``pd_file`` / ``i_file`` that is set is checked even when ``mode`` does not use it
    (right kind of net, trained for the loop's dt): a bad file must fail when it is given,
    not minutes later when someone switches the mode in flight.

    An unforeseen error from loading a named file becomes a ConfigError naming the
    parameter and the file (:func:`~blimp_snn_ros.common.named_file`): the nets are checked
    before the build, so an error from the build itself is a bug and keeps its type.
    """
    with named_file("gains_file", gains_file):
        gains = load_pid_gains(gains_file or None)
    for path, kind, param in ((pd_file, "pd", "pd_file"), (i_file, "i", "i_file")):
        if path:
            with named_file(param, path):
                load_net(path, kind, gains.dt)
    return build_controller(mode, gains=gains, pd_file=pd_file or None, i_file=i_file or None)


def _fingerprint(mode: str, pd_file: str, i_file: str, gains_file: str) -> tuple:
    """What the built controller depends on: the mode, each named file and its contents.

    Why: ``ros2 param load`` (or a ``ros2 param set`` run twice) sets every parameter to
    the value it has, and each build parameter set rebuilt the controller and reset it: the
    integral that holds a heavy blimp up was gone in flight. A set that changes nothing
    keeps the running controller and its state; a file changed on disk under the same name
    is a change (reloading a retrained net by setting its path again still works). A file
    that cannot be read gives a fingerprint of its own, so the build refuses it as usual.
    """
    out: list[Any] = [mode]
    for path in (pd_file, i_file, gains_file):
        try:
            data = read_file_bytes(path, regular_only=True) if path else b""
            digest = hashlib.sha256(data).hexdigest() if path else ""
        except OSError as exc:
            digest = f"unreadable: {exc}"
        out += [path, digest]
    return tuple(out)


MIN_RESET_PERIODS = 1.25
"""``reset_after_s`` is at least this many controller periods: flown ticks are one period
apart, and a quarter of one is room for their jitter."""


def reset_too_short(reset_after_s: float, dt: float) -> str | None:
    """Why ``reset_after_s`` cannot be used with a ``dt`` controller (None: it can). Flown
    ticks are one period apart, and a gap of ``reset_after_s`` or more resets: 0 or 0.1 s
    reset the controller at every 0.1 s tick (the integral never built up, the derivative
    was always 0), which no one asks for; 0 does not mean "never" either."""
    least = MIN_RESET_PERIODS * dt
    if reset_after_s >= least - 1e-12:
        return None
    return (f"reset_after_s {reset_after_s:g} s is below {MIN_RESET_PERIODS:g} controller "
            f"periods ({least:g} s): ticks are {dt:g} s apart, so it would reset the "
            "controller at every tick, or at every late one")  # fmt: skip


class ControllerNode(Node):
    """Runs one core controller on a timer; see the module docstring for the input rule."""

    def __init__(self, **kwargs) -> None:
        super().__init__("controller", **kwargs)
        try:
            self._declare()
        except ParameterException as exc:
            raise ConfigError("controller parameters", None, str(exc)) from exc
        self.controller = make_controller(self.mode, self.pd_file, self.i_file, self.gains_file)
        why = reset_too_short(self.reset_after_s, self.controller.dt)
        if why:
            raise ConfigError("reset_after_s", None, why)
        self._built = _fingerprint(self.mode, self.pd_file, self.i_file, self.gains_file)
        """What the running controller was built from (:func:`_fingerprint`)."""
        self._pending: Controller | None = None
        self.gate = InputGate(**{n: getattr(self, n) for n in GATE_PARAMS},
                              last_flown_s=elapsed_s(self))  # fmt: skip
        self.command_v = 0.0
        self.counts = dict(ticks=0, refused_ticks=0, invalid_ranges=0, bad_setpoints=0, resets=0)
        self._window_faults: dict[str, str] = {}
        """Faults since the last diagnostic: short kind -> latest full message."""

        self.cmd_pub = self.create_publisher(Float64, COMMAND_TOPIC, COMMAND_QOS)
        self.err_pub = self.create_publisher(Float64, ERROR_TOPIC, COMMAND_QOS)
        self.term_pubs: dict[str, object] = {}
        for name in self.controller.terms:  # up front, so recorders see them from the start
            self._term_pub(name)
        self.create_subscription(Range, RANGE_TOPIC, self.on_range, SENSOR_QOS)
        self.qos_watch = QosWatch(self)
        self._setpoint_topic = self.resolve_topic_name(SETPOINT_TOPIC)
        watch = self.qos_watch.callbacks(self._setpoint_topic, SETPOINT_QOS)
        self.create_subscription(Float64, SETPOINT_TOPIC, self.on_setpoint, SETPOINT_QOS,
                                 event_callbacks=watch)  # fmt: skip
        self.timer = Ticker(self, self.controller.dt, self.tick)
        add_parameter_callbacks(self, self.validate, self.apply)
        self.diagnostics = Diagnostics(self, self.status, timer=False)  # published by tick
        self.get_logger().info(f"mode {self.mode}, {1 / self.controller.dt:g} Hz")

    def _declare(self) -> None:
        self.mode: str = declare(self, "mode", "pid", "Control law.", choices=MODES)
        self.pd_file: str = declare(self, "pd_file", "", "PD net file; empty = shipped.")
        self.i_file: str = declare(self, "i_file", "", "Integral net file; empty = shipped.")
        self.gains_file: str = declare(
            self, "gains_file", "", "PID gains YAML; empty = shipped params/pid.yaml."
        )
        self.stale_timeout_s: float = declare(
            self, "stale_timeout_s", STALE_TIMEOUT_S, "Older range readings give 0 V, s.",
            low=0.01, high=10.0,
        )  # fmt: skip
        self.reset_after_s: float = declare(
            self, "reset_after_s", RESET_AFTER_S,
            "Reset the controller after a fault this long, s.",
            low=0.0, high=600.0,
        )  # fmt: skip
        self.min_range_m: float = declare(
            self, "min_range_m", MIN_RANGE_M, "Readings below are invalid, m.", low=0.0, high=100.0
        )
        self.max_range_m: float = declare(
            self, "max_range_m", MAX_RANGE_M, "Readings above are invalid, m.", low=0.0, high=100.0
        )
        if not self.min_range_m < self.max_range_m:
            raise ConfigError("min_range_m", None, f"{self.min_range_m} must be < max_range_m")

    @property
    def setpoint_m(self) -> float | None:
        return self.gate.setpoint_m

    @property
    def range_m(self) -> float | None:
        return self.gate.range_m

    @property
    def fault(self) -> str:
        return self.gate.fault

    def on_range(self, msg: Range) -> None:
        if not self.gate.on_range(msg.range, elapsed_s(self), (msg.min_range, msg.max_range)):
            self.counts["invalid_ranges"] += 1

    def on_setpoint(self, msg: Float64) -> None:
        self.qos_watch.seen(self._setpoint_topic)
        if self.gate.on_setpoint(msg.data):
            return
        self.counts["bad_setpoints"] += 1
        self.get_logger().warning(
            f"ignored setpoint {msg.data} m: outside [{self.min_range_m}, {self.max_range_m}] m;"
            f" keeping {self.setpoint_m}"
        )

    def tick(self) -> None:
        try:
            self._control()
        finally:  # after the command: it goes out first
            self.diagnostics.maybe_publish()

    def _control(self) -> None:
        now = elapsed_s(self)
        self.counts["ticks"] += 1
        verdict = self.gate.tick(now)
        if verdict.fault:
            self.counts["refused_ticks"] += 1
            self._window_faults[" ".join(verdict.fault.split()[:2])] = verdict.fault
            self._publish(self.cmd_pub, 0.0)
            self.command_v = 0.0
            self.get_logger().warning(f"0 V: {verdict.fault}", throttle_duration_sec=2.0)
            return
        if verdict.reset:
            self.controller.reset()
            self.counts["resets"] += 1
        self.command_v = self.controller.step(verdict.error)
        self._publish(self.cmd_pub, self.command_v)
        self._publish(self.err_pub, verdict.error)
        for name, value in self.controller.terms.items():
            self._publish(self._term_pub(name), value)

    def _term_pub(self, name: str):
        """The controller/<name> publisher, created when a controller first has that term."""
        pub = self.term_pubs.get(name)
        if pub is None:
            pub = self.term_pubs[name] = self.create_publisher(
                Float64, TERM_TOPIC.format(name), COMMAND_QOS
            )
        return pub

    @staticmethod
    def _publish(pub, value: float) -> None:
        pub.publish(Float64(data=float(value)))

    def validate(self, params: list[Parameter]):
        """On-set: check values, and build the controller a build parameter change asks for."""
        self._pending = None  # a candidate of a change refused later must never be swapped in
        new = {p.name: p.value for p in params}
        lo = new.get("min_range_m", self.min_range_m)
        hi = new.get("max_range_m", self.max_range_m)
        if not lo < hi:
            return refuse(f"min_range_m ({lo}) must be below max_range_m ({hi})")
        why = reset_too_short(new.get("reset_after_s", self.reset_after_s), self.controller.dt)
        if why:
            return refuse(why)
        sp = self.gate.setpoint_m
        if sp is not None and not lo <= sp <= hi:  # (kept, it drove the blimp to the window's
            # edge, where every reading is refused: full thrust, then 0 V, in turn)
            return refuse(f"the setpoint {sp} m is outside [{lo}, {hi}] m; send a setpoint "
                          "inside the new range first")  # fmt: skip
        if not any(n in new for n in BUILD_PARAMS):
            return accept()
        values = [str(new.get(n, getattr(self, n))) for n in BUILD_PARAMS]
        built = _fingerprint(*values)
        if built == self._built:
            return accept()  # the running controller, state and all (see _fingerprint)
        try:
            candidate = make_controller(*values)
        except BlimpSnnError as exc:
            return refuse(str(exc))
        except Exception as exc:  # last resort: the old controller keeps flying
            return refuse_unexpected(self, params, exc)
        if abs(candidate.dt - self.controller.dt) > 1e-12:
            return refuse(
                f"gains file dt_s {candidate.dt} s differs from the running {self.controller.dt} s;"
                " restart the node to change the rate"
            )
        self._pending = candidate
        self._pending_built = built
        return accept()

    def apply(self, params: list[Parameter]) -> None:
        """Post-set: cache the values; swap in the controller built by :meth:`validate`."""
        for p in params:
            if p.name in CACHED:
                setattr(self, p.name, p.value)
            if p.name in GATE_PARAMS:
                setattr(self.gate, p.name, p.value)
        if self._pending is not None:
            self.controller, self._pending = self._pending, None
            self._built = self._pending_built
            self.controller.reset()
            for name in self.controller.terms:
                self._term_pub(name)
            self.get_logger().info(f"controller replaced: mode {self.mode}, state reset")

    def close(self) -> None:
        """Shutdown: 0 V on motor_command, then wait (bounded) until the subscribers have it.

        A reliable publish is only queued; a process that exits at once can take its last
        message with it, and the motor would hold the previous command until its watchdog.
        """
        self.command_v = 0.0
        try:
            self.timer.cancel()  # no tick after the 0 V (a test may spin on after close)
            self._publish(self.cmd_pub, 0.0)
            self.cmd_pub.wait_for_all_acked(Duration(seconds=CLOSE_ACK_TIMEOUT_S))
        except RCLError as exc:  # the context went down under us (not by our signals)
            self.get_logger().error(f"0 V motor_command not sent: {exc}")

    def status(self):
        level = WARN if self._window_faults or self.qos_watch.mismatch else OK
        if self._window_faults:
            message = "0 V commanded: " + "; ".join(self._window_faults.values())
        else:
            message = f"{self.mode}: flying"
        if self.qos_watch.mismatch:
            message += "; " + "; ".join(self.qos_watch.warnings())
        self._window_faults = {}
        """Faults since the last diagnostic: short kind -> latest full message."""
        values = dict(
            mode=self.mode,
            period_s=self.controller.dt,  # (the tick a recording is read on: records/flights)
            range_m=self.range_m,
            setpoint_m=self.setpoint_m,
            command_v=round(self.command_v, 4),
            **self.counts,
        )
        return level, message, values


def main(args: list[str] | None = None) -> int:
    return run(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
