"""The ``controller`` node: range + altitude setpoint -> motor command at 10 Hz.

The control law is :func:`blimp_snn_core.controllers.build_controller` (modes ``pid``,
``pd``, ``snn_pd``, ``pd_snn_i``, ``snn_full``); this node only wires it to ROS. The tick
is a timer on the node clock, so with ``use_sim_time`` it follows the simulator's /clock.
Its period is the gains file's ``dt_s`` (0.1 s), the rate the SNN files were trained for.

Input rule (never a stale command): each tick looks at the newest range reading. It is
refused, and the tick publishes 0 V and nothing else, when there is no reading yet, when
it arrived more than ``stale_timeout_s`` ago (on the node clock, at receipt), or when it
is not inside ``[min_range_m, max_range_m]`` (the lidar publishes REP-117 ``-inf``, ``+inf``
and ``NaN`` for invalid readings; none lies inside). Likewise before the first valid
setpoint; a non-finite or out-of-range setpoint is ignored (the previous one stays). While
refused the controller is not stepped; if the fault lasted ``reset_after_s`` or more, the
controller is reset before its next step (integral and network state from before a long
gap describe a blimp that has since sunk; a short dropout keeps the integral that holds
the blimp up). Every refused tick counts in the WARN diagnostic.

``pd_file`` and ``i_file`` are validated whenever set (at start and at run time), also when
the mode does not use them. Run-time change of ``mode``, ``pd_file``, ``i_file`` or
``gains_file``: the on-set callback
builds the new controller (an unknown mode or a bad file refuses the change with the
error as the reason, the old controller keeps flying); the post-set callback swaps it in.
The new controller starts from reset state. A gains file with another ``dt_s`` is refused.
"""

from __future__ import annotations

import math

from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Range
from std_msgs.msg import Float64

from blimp_snn_core.control import Controller
from blimp_snn_core.controllers import MODES, build_controller, load_net
from blimp_snn_core.errors import BlimpSnnError, ConfigError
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
    accept,
    declare,
    now_s,
    refuse,
    run,
)

BUILD_PARAMS = ("mode", "pd_file", "i_file", "gains_file")
CACHED = (*BUILD_PARAMS, "stale_timeout_s", "reset_after_s", "min_range_m", "max_range_m")


def make_controller(mode: str, pd_file: str, i_file: str, gains_file: str) -> Controller:
    """The core controller for these parameter values ("" = the shipped file).

    A ``pd_file`` / ``i_file`` that is set is checked even when ``mode`` does not use it
    (right kind of net, trained for the loop's dt): a bad file must fail when it is given,
    not minutes later when someone switches the mode in flight.
    """
    gains = load_pid_gains(gains_file or None)
    controller = build_controller(
        mode, gains=gains, pd_file=pd_file or None, i_file=i_file or None
    )
    for path, kind in ((pd_file, "pd"), (i_file, "i")):
        if path:
            load_net(path, kind, gains.dt)
    return controller


class ControllerNode(Node):
    """Runs one core controller on a timer; see the module docstring for the input rule."""

    def __init__(self, **kwargs) -> None:
        super().__init__("controller", **kwargs)
        try:
            self._declare()
        except ParameterException as exc:
            raise ConfigError("controller parameters", None, str(exc)) from exc
        self.controller = make_controller(self.mode, self.pd_file, self.i_file, self.gains_file)
        self._pending: Controller | None = None
        self.range_m: float | None = None
        self.range_rx_s = -math.inf
        self.setpoint_m: float | None = None
        self.command_v = 0.0
        self.fault = "no range yet"
        self._fault_since: float | None = now_s(self)
        self.counts = dict(ticks=0, refused_ticks=0, invalid_ranges=0, bad_setpoints=0, resets=0)
        self._window_faults: dict[str, str] = {}
        """Faults since the last diagnostic: short kind -> latest full message."""

        self.cmd_pub = self.create_publisher(Float64, COMMAND_TOPIC, COMMAND_QOS)
        self.err_pub = self.create_publisher(Float64, ERROR_TOPIC, COMMAND_QOS)
        self.term_pubs: dict[str, object] = {}
        for name in self.controller.terms:  # up front, so recorders see them from the start
            self._term_pub(name)
        self.create_subscription(Range, RANGE_TOPIC, self.on_range, SENSOR_QOS)
        self.create_subscription(Float64, SETPOINT_TOPIC, self.on_setpoint, SETPOINT_QOS)
        self.timer = self.create_timer(self.controller.dt, self.tick)
        self.add_on_set_parameters_callback(self.validate)
        self.add_post_set_parameters_callback(self.apply)
        self.diagnostics = Diagnostics(self, self.status)
        self.get_logger().info(f"mode {self.mode}, {1 / self.controller.dt:g} Hz")

    def _declare(self) -> None:
        self.mode: str = declare(self, "mode", "pid", "Control law.", choices=MODES)
        self.pd_file: str = declare(self, "pd_file", "", "PD net file; empty = shipped.")
        self.i_file: str = declare(self, "i_file", "", "Integral net file; empty = shipped.")
        self.gains_file: str = declare(
            self, "gains_file", "", "PID gains YAML; empty = shipped params/pid.yaml."
        )
        self.stale_timeout_s: float = declare(
            self, "stale_timeout_s", 0.25, "Older range readings give 0 V, s.", low=0.01, high=10.0
        )
        self.reset_after_s: float = declare(
            self, "reset_after_s", 1.0, "Reset the controller after a fault this long, s.",
            low=0.0, high=600.0,
        )  # fmt: skip
        self.min_range_m: float = declare(
            self, "min_range_m", 0.1, "Readings below are invalid, m.", low=0.0, high=100.0
        )
        self.max_range_m: float = declare(
            self, "max_range_m", 12.0, "Readings above are invalid, m.", low=0.0, high=100.0
        )
        if not self.min_range_m < self.max_range_m:
            raise ConfigError("min_range_m", None, f"{self.min_range_m} must be < max_range_m")

    def _valid_height(self, x: float) -> bool:
        return math.isfinite(x) and self.min_range_m <= x <= self.max_range_m

    def on_range(self, msg: Range) -> None:
        self.range_m, self.range_rx_s = float(msg.range), now_s(self)
        if not self._valid_height(self.range_m):
            self.counts["invalid_ranges"] += 1

    def on_setpoint(self, msg: Float64) -> None:
        if self._valid_height(msg.data):
            self.setpoint_m = float(msg.data)
            return
        self.counts["bad_setpoints"] += 1
        self.get_logger().warning(
            f"ignored setpoint {msg.data} m: outside [{self.min_range_m}, {self.max_range_m}] m;"
            f" keeping {self.setpoint_m}"
        )

    def input_fault(self, now: float) -> str:
        """Why this tick may not fly ("" when the inputs are usable)."""
        if self.range_m is None:
            return "no range yet"
        age = now - self.range_rx_s
        if not 0.0 <= age <= self.stale_timeout_s:
            return f"range stale ({age:.2f} s old, limit {self.stale_timeout_s} s)"
        if not self._valid_height(self.range_m):
            return (
                f"invalid range {self.range_m} m (valid: [{self.min_range_m}, "
                f"{self.max_range_m}] m)"
            )
        if self.setpoint_m is None:
            return "no setpoint yet"
        return ""

    def tick(self) -> None:
        now = now_s(self)
        self.counts["ticks"] += 1
        fault = self.input_fault(now)
        if fault:
            if self._fault_since is None:
                self._fault_since = now
            self.fault = fault
            self.counts["refused_ticks"] += 1
            self._window_faults[" ".join(fault.split()[:2])] = fault
            self._publish(self.cmd_pub, 0.0)
            self.command_v = 0.0
            self.get_logger().warning(f"0 V: {fault}", throttle_duration_sec=2.0)
            return
        if self._fault_since is not None:
            if now - self._fault_since >= self.reset_after_s:
                self.controller.reset()
                self.counts["resets"] += 1
            self._fault_since = None
            self.fault = ""
        error = self.setpoint_m - self.range_m
        self.command_v = self.controller.step(error)
        self._publish(self.cmd_pub, self.command_v)
        self._publish(self.err_pub, error)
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
        new = {p.name: p.value for p in params}
        lo = new.get("min_range_m", self.min_range_m)
        hi = new.get("max_range_m", self.max_range_m)
        if not lo < hi:
            return refuse(f"min_range_m ({lo}) must be below max_range_m ({hi})")
        if not any(n in new for n in BUILD_PARAMS):
            return accept()
        values = [str(new.get(n, getattr(self, n))) for n in BUILD_PARAMS]
        try:
            candidate = make_controller(*values)
        except BlimpSnnError as exc:
            return refuse(str(exc))
        if abs(candidate.dt - self.controller.dt) > 1e-12:
            return refuse(
                f"gains file dt_s {candidate.dt} s differs from the running {self.controller.dt} s;"
                " restart the node to change the rate"
            )
        self._pending = candidate
        return accept()

    def apply(self, params: list[Parameter]) -> None:
        """Post-set: cache the values; swap in the controller built by :meth:`validate`."""
        for p in params:
            if p.name in CACHED:
                setattr(self, p.name, p.value)
        if self._pending is not None:
            self.controller, self._pending = self._pending, None
            self.controller.reset()
            for name in self.controller.terms:
                self._term_pub(name)
            self.get_logger().info(f"controller replaced: mode {self.mode}, state reset")

    def status(self):
        level = WARN if self._window_faults else OK
        if self._window_faults:
            message = "0 V commanded: " + "; ".join(self._window_faults.values())
        else:
            message = f"{self.mode}: flying"
        self._window_faults = {}
        """Faults since the last diagnostic: short kind -> latest full message."""
        values = dict(
            mode=self.mode,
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
