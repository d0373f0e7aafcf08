"""The ``sim`` node: the simulated blimp (core plant) as a ROS node that owns the clock.

Subscribes ``actuator_state`` (from the ``motor`` node's ``sim`` backend: servo angle and
applied motor voltage, already sequenced) and runs only the physics the motor node does not:
rotor lag and thrust law, vertical dynamics, air currents, lidar
(:meth:`Blimp.step_applied`). The last actuator state is held for at most
``actuator_timeout_s`` of simulated time (default 0.5 s, the motor watchdog's): after that
the motor effort is taken as 0 V, as a real ESC cuts an input that stopped arriving, so a
motor node that died or was stopped never leaves the blimp on its last thrust. Before the
first state the motors are off.

Publishes, in simulated time:

* ``/clock`` (rosgraph_msgs/Clock) every ``step_s`` of simulated time, so the other nodes run
  with ``use_sim_time:=true`` (their timers, watchdogs and stale checks follow it);
* ``range`` exactly as the ``lidar`` node does (sensor_msgs/Range, INFRARED, 2-degree field
  of view, 0.1-12 m, frame ``lidar_link``, sensor-data QoS) at ``range_rate_hz``, with
  ``variance`` the simulated noise's; the core lidar model clips to 0.1-12 m, so the
  simulator never publishes the REP-117 +-inf/NaN the real driver can;
* ``sim/altitude`` (geometry_msgs/PointStamped, z = true altitude, m) for scoring.

Time: a wall-clock timer advances the simulation so that simulated time runs at
``real_time_factor`` x wall time (1.0 = real time). Each tick computes how many steps are
due since the start (or the last factor change), so timer jitter does not accumulate; at
most ``MAX_CATCH_UP`` steps run per tick, so an overloaded machine runs slower rather than
jumping (the diagnostic reports the achieved factor). ``paused`` holds the clock (it is
still published) so a launcher can start every node, then unpause. A lockstep mode (wait
for each command before advancing) was not chosen: the real loop has no acknowledgement
between lidar, controller and motor, and pacing keeps their true asynchronous timing.

Run-time parameters: ``buoyancy`` (preset of params/blimp.yaml), ``buoyancy_trim_n`` (added
force, N), ``disturbance_n`` (extra vertical force, N), ``real_time_factor``, ``paused``.
"""

from __future__ import annotations

import math
import time

from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PointStamped
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, Range

from blimp_snn_core.drivers import tfmini
from blimp_snn_core.errors import BlimpSnnError, ConfigError
from blimp_snn_core.plants import Blimp, load_blimp_params
from blimp_snn_ros.common import (
    ACTUATOR_TOPIC,
    CLOCK_TOPIC,
    COMMAND_QOS,
    LIDAR_FRAME,
    MOTOR_JOINT,
    OK,
    RANGE_TOPIC,
    SENSOR_QOS,
    SERVO_JOINT,
    SIM_ALTITUDE_TOPIC,
    WARN,
    Diagnostics,
    accept,
    declare,
    refuse,
    run,
)

MAX_CATCH_UP = 20
"""Most simulation steps one wall-timer tick may run."""


class SimNode(Node):
    """The blimp plant on a paced clock; see the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("sim", **kwargs)
        if self.get_parameter("use_sim_time").value:
            raise ConfigError("use_sim_time", None, "the simulator publishes /clock; leave it off")
        try:
            self._declare()
        except ParameterException as exc:
            raise ConfigError("sim parameters", None, str(exc)) from exc
        self.params = load_blimp_params(self.params_file or None, buoyancy=self.buoyancy)
        self.blimp = Blimp(self.params, dt=self.step_s, seed=self.seed)
        self.blimp.reset(self.initial_altitude_m)
        self._apply_forces(self.params.dynamics.net_buoyancy_n)
        self.range_every = max(1, round(1.0 / (self.range_rate_hz * self.step_s)))
        self.steps = 0
        self.servo_deg, self.motor_v = 0.0, 0.0
        self.bad_actuator_msgs = 0
        self.stale_actuator_events = 0
        self._actuator_step: int | None = None
        self._stale_steps = max(1, round(self.actuator_timeout_s / self.step_s))
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._rebase()

        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, 10)
        self.range_pub = self.create_publisher(Range, RANGE_TOPIC, SENSOR_QOS)
        self.alt_pub = self.create_publisher(PointStamped, SIM_ALTITUDE_TOPIC, COMMAND_QOS)
        self.create_subscription(JointState, ACTUATOR_TOPIC, self.on_actuator, COMMAND_QOS)
        self.timer = self.create_timer(self._period(), self.on_timer, clock=self._wall)
        self.add_on_set_parameters_callback(self.validate)
        self.add_post_set_parameters_callback(self.apply)
        self.diagnostics = Diagnostics(self, self.status, rate_hz=1.0)
        self._publish_clock()
        self._publish_range()

    def _declare(self) -> None:
        self.params_file: str = declare(
            self, "params_file", "", "Blimp constants YAML; empty = shipped.", read_only=True
        )
        self.buoyancy: str = declare(self, "buoyancy", "negative", "Buoyancy preset.",
                                     choices=("negative", "neutral"))  # fmt: skip
        self.buoyancy_trim_n: float = declare(
            self, "buoyancy_trim_n", 0.0, "Force added to the preset's buoyancy, N (up +).",
            low=-1.0, high=1.0,
        )  # fmt: skip
        self.disturbance_n: float = declare(
            self, "disturbance_n", 0.0, "Extra vertical force, N (up +).", low=-1.0, high=1.0
        )
        self.real_time_factor: float = declare(
            self, "real_time_factor", 1.0, "Simulated s per wall s.", low=0.01, high=100.0
        )
        self.paused: bool = declare(self, "paused", False, "Hold the clock.")
        self.step_s: float = declare(self, "step_s", 0.01, "Physics and /clock step, s.",
                                     low=0.001, high=0.1, read_only=True)  # fmt: skip
        self.range_rate_hz: float = declare(self, "range_rate_hz", 50.0, "Range rate, Hz.",
                                            low=1.0, high=1000.0, read_only=True)  # fmt: skip
        self.initial_altitude_m: float = declare(
            self, "initial_altitude_m", 0.5, "Start altitude, at rest, m.", low=0.0,
            high=100.0, read_only=True,
        )  # fmt: skip
        self.seed: int = declare(self, "seed", 0, "Noise seed.", low=0, high=2**31 - 1,
                                 read_only=True)  # fmt: skip
        self.actuator_timeout_s: float = declare(
            self, "actuator_timeout_s", 0.5,
            "An actuator_state older than this (simulated s) counts as 0 V motor effort.",
            low=0.01, high=10.0, read_only=True,
        )  # fmt: skip

    @property
    def sim_time_s(self) -> float:
        return self.steps * self.step_s

    def _period(self) -> float:
        return self.step_s / self.real_time_factor

    def _rebase(self) -> None:
        """Pace from now: the steps due are counted from this wall time and step."""
        self._base = (self._wall.now().nanoseconds * 1e-9, self.steps)
        self._mark = (time.monotonic(), self.steps)
        self.achieved_factor = math.nan

    def _apply_forces(self, preset_n: float) -> None:
        self.blimp.net_buoyancy_n = preset_n + self.buoyancy_trim_n
        self.blimp.disturbance_n = self.disturbance_n

    def on_actuator(self, msg: JointState) -> None:
        try:
            servo = msg.position[msg.name.index(SERVO_JOINT)]
            motor = msg.effort[msg.name.index(MOTOR_JOINT)]
        except (ValueError, IndexError):
            self.bad_actuator_msgs += 1
            self.get_logger().warning(
                f"actuator_state without {SERVO_JOINT} position / {MOTOR_JOINT} effort: "
                f"names {list(msg.name)}; ignored", throttle_duration_sec=2.0,
            )  # fmt: skip
            return
        if not (math.isfinite(servo) and math.isfinite(motor)):
            self.bad_actuator_msgs += 1
            return
        deg = math.degrees(servo)
        # The sequencer reports its ends exactly; snap float round-off of rad <-> deg.
        for end in (0.0, 180.0):
            if abs(deg - end) < 1e-6:
                deg = end
        self.servo_deg, self.motor_v = deg, max(0.0, motor)
        self._actuator_step = self.steps

    def _check_stale(self) -> None:
        """Zero the held motor effort once actuator_state is older than the timeout."""
        last = self._actuator_step
        if last is not None and self.motor_v != 0.0 and self.steps - last > self._stale_steps:
            self.motor_v = 0.0
            self.stale_actuator_events += 1
            self.get_logger().warning(
                f"no actuator_state for {self.actuator_timeout_s:g} s (simulated); "
                "motor effort taken as 0 V", throttle_duration_sec=2.0,
            )  # fmt: skip

    def on_timer(self) -> None:
        if self.paused:
            self._publish_clock()
            return
        wall0, step0 = self._base
        wall = self._wall.now().nanoseconds * 1e-9
        due = step0 + int((wall - wall0) * self.real_time_factor / self.step_s) - self.steps
        for _ in range(min(due, MAX_CATCH_UP)):
            self._check_stale()
            self.blimp.step_applied(self.motor_v, self.servo_deg)
            self.steps += 1
            if self.steps % self.range_every == 0:
                self._publish_range()
        if due > MAX_CATCH_UP:  # too slow: drop the backlog instead of jumping later
            self._base = (wall, self.steps)
        if due > 0:
            self._publish_clock()
            alt = PointStamped()
            alt.header.stamp = self._stamp()
            alt.header.frame_id = "world"
            alt.point.z = self.blimp.true_altitude
            self.alt_pub.publish(alt)

    def _stamp(self) -> TimeMsg:
        sec, nanosec = divmod(round(self.sim_time_s * 1e9), 1_000_000_000)
        return TimeMsg(sec=sec, nanosec=nanosec)

    def _publish_clock(self) -> None:
        self.clock_pub.publish(ClockMsg(clock=self._stamp()))

    def _publish_range(self) -> None:
        lp = self.params.lidar
        msg = Range(
            radiation_type=Range.INFRARED,
            field_of_view=tfmini.FIELD_OF_VIEW_RAD,
            min_range=tfmini.MIN_RANGE_M,
            max_range=tfmini.MAX_RANGE_M,
            range=self.blimp.lidar.measure(self.blimp.true_altitude),
            variance=lp.noise_sigma_m**2,
        )
        msg.header.stamp = self._stamp()
        msg.header.frame_id = LIDAR_FRAME
        self.range_pub.publish(msg)

    def validate(self, params: list[Parameter]):
        for p in params:
            if p.name == "buoyancy":
                try:
                    load_blimp_params(self.params_file or None, buoyancy=p.value)
                except BlimpSnnError as exc:
                    return refuse(str(exc))
        return accept()

    def apply(self, params: list[Parameter]) -> None:
        names = {p.name for p in params}
        for p in params:
            if p.name in ("buoyancy", "buoyancy_trim_n", "disturbance_n", "real_time_factor",
                          "paused"):  # fmt: skip
                setattr(self, p.name, p.value)
        if names & {"buoyancy", "buoyancy_trim_n", "disturbance_n"}:
            preset = load_blimp_params(self.params_file or None, buoyancy=self.buoyancy)
            self._apply_forces(preset.dynamics.net_buoyancy_n)
            self.get_logger().info(
                f"forces: buoyancy {self.blimp.net_buoyancy_n:+.4f} N, "
                f"disturbance {self.blimp.disturbance_n:+.4f} N"
            )
        if names & {"real_time_factor", "paused"}:
            self._rebase()
            self.timer.cancel()
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(self._period(), self.on_timer, clock=self._wall)

    def status(self):
        t, k = time.monotonic(), self.steps
        t0, k0 = self._mark
        self._mark = (t, k)
        factor = (k - k0) * self.step_s / (t - t0) if t > t0 else math.nan
        values = dict(
            sim_time_s=round(self.sim_time_s, 2),
            altitude_m=round(self.blimp.true_altitude, 4),
            real_time_factor=self.real_time_factor,
            achieved_factor=round(factor, 2),
            servo_deg=round(self.servo_deg, 1),
            motor_v=round(self.motor_v, 3),
            net_buoyancy_n=round(self.blimp.net_buoyancy_n, 4),
            disturbance_n=self.blimp.disturbance_n,
            bad_actuator_msgs=self.bad_actuator_msgs,
            stale_actuator_events=self.stale_actuator_events,
        )
        if self.paused:
            return OK, "paused", values
        if k > k0 and factor < 0.8 * self.real_time_factor:
            return WARN, f"running at {factor:.2f}x, asked {self.real_time_factor}x", values
        return OK, f"t = {self.sim_time_s:.1f} s", values


def main(args: list[str] | None = None) -> int:
    return run(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
