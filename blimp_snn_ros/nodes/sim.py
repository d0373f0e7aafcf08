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

* ``/clock`` (rosgraph_msgs/Clock) every ``step_s`` of simulated time (lockstep: at each
  control tick, with ``sim/altitude``), so the other nodes run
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
still published) so a launcher can start every node, then unpause.

Lockstep (``lockstep: true``): paced time lets the loop's reaction (DDS, executors, the
control law: 1-5 ms of wall time) grow into simulated time as the factor grows, so at 30x
the command lands a third of a control period late and the PID's overshoot doubles.
In lockstep the simulator holds the clock at every control tick (multiples of
``control_period_s``, default the gains file's ``dt_s``) until the tick's answer is in, as
Gazebo's lockstep does, and publishes /clock only at the ticks, so every node sees the
same sequence of clocks at any speed (``sim/altitude`` goes out at the release, stamped
with the tick, so that a recorder logs it at the tick). The answer is the controller's
``motor_command`` for the tick (subscribed in lockstep only: the controller publishes
exactly one per tick, 0 V on a refused one) and the motor's ``actuator_state`` for it.
Either alone is ambiguous: the motor publishes a state on its output timer (which fires
once per tick, the clock jumping a whole period) and one on every command, and the two
writers' messages may arrive in either order. So the tick is released once the command is
in and ``STATES_PER_TICK`` (2) states arrived during the hold: the later of the motor's two
was published after it had taken the command, whatever the order (this assumes the motor's
``output_rate_hz`` >= 1 / ``control_period_s``; its default is 50 Hz; the first tick
needs one state: its /clock starts the motor's simulated time, and its timer may not
fire on that jump). While held, the
tick's /clock is re-sent every ``HOLD_REPUBLISH_S``, 1 us later each time (see on_timer).
With ``real_time_factor: 0`` (lockstep only) the steps run as fast as the loop answers.
No answer within ``lockstep_timeout_s`` (wall) releases the tick anyway and counts a
timeout (WARN diagnostic with the count; the log names what was missing): a stopped
controller must not freeze the clock.

Run-time parameters: ``buoyancy`` (preset of params/blimp.yaml), ``buoyancy_trim_n`` (added
force, N), ``disturbance_n`` (extra vertical force, N), ``real_time_factor``, ``paused``.

Bad ``actuator_state`` messages (no servo / motor joint, a non-finite value, a negative
motor effort, a servo position outside ``[0, pi]``) are counted, turn the next diagnostic
WARN with the reason, and are ignored: the last good state stays, and the actuator timeout
zeroes it if only bad ones follow. A finite effort above the blimp's ``u_max_v`` is
saturated there, as the H-bridge and the rotor model do, and reported (WARN): a motor node
run with another ``u_max_v`` than ``params/blimp.yaml``'s sends such efforts, and ignoring
them would stall the rotor on a configuration mismatch.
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
from std_msgs.msg import Float64

from blimp_snn_core.drivers import tfmini
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.pid import load_pid_gains
from blimp_snn_core.plants import Blimp, check_start_altitude, load_blimp_params
from blimp_snn_ros.common import (
    ACTUATOR_TOPIC,
    CLOCK_TOPIC,
    COMMAND_QOS,
    COMMAND_TOPIC,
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
    add_parameter_callbacks,
    declare,
    named_file,
    refuse,
    run,
)

MAX_CATCH_UP = 20
"""Most simulation steps one wall-timer tick may run."""
UNPACED_POLL_S = 0.002
STATES_PER_TICK = 2
"""actuator_states the motor publishes at a lockstep tick: one from its output timer (the
clock jumps a whole control period, so it fires once) and one answering the command."""
HOLD_REPUBLISH_S = 0.01
"""Wall s after which a held tick's /clock is sent again (a best-effort reader lost it)."""
"""Wall period of the timer in unpaced lockstep: it only starts the run and watches timeouts."""
EFFORT_TOLERANCE_V = 1e-9
"""Round-off allowed on the motor effort's bounds [0, u_max_v] (then clipped to them)."""
SERVO_TOLERANCE_RAD = 1e-6
"""Round-off allowed on the servo position's bounds [0, pi] (0 up, pi down)."""


MIN_REAL_TIME_FACTOR = 1e-3
"""Slowest pacing, simulated s per wall s (0 itself is unpaced). Why a floor: below about
1e-12 the step's wall period overflowed rcl's int64 nanoseconds, the timer was lost and
/clock stopped for good while the diagnostics said OK; 1e-3 is already 10 s a step."""


def _too_slow(factor: float) -> str:
    return (f"{factor:g} is below {MIN_REAL_TIME_FACTOR:g} (one 0.01 s step every "
            f"{0.01 / MIN_REAL_TIME_FACTOR:g} s of wall time); use 0 (lockstep) or more")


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
        with named_file("params_file", self.params_file):
            self.params = load_blimp_params(self.params_file or None,
                                            buoyancy=self.buoyancy or None)  # fmt: skip
        self._preset_n = self.params.dynamics.net_buoyancy_n
        self._pending_preset_n: float | None = None
        check_start_altitude(self.initial_altitude_m, self.params, "initial_altitude_m")
        self.blimp = Blimp(self.params, dt=self.step_s, seed=self.seed)
        self.blimp.reset(self.initial_altitude_m)  # (in the room: reset would clamp it)
        self._apply_forces(self.params.dynamics.net_buoyancy_n)
        self.range_every = max(1, round(1.0 / (self.range_rate_hz * self.step_s)))
        self.steps = 0
        self.servo_deg, self.motor_v = 0.0, 0.0
        self.bad_actuator_msgs = 0
        self._bad_actuator_window: tuple[int, str] = (0, "")
        self.saturated_actuator_msgs = 0
        self._saturated_window: tuple[int, float] = (0, 0.0)
        """Bad actuator_state messages since the last diagnostic, and the latest reason."""
        self.stale_actuator_events = 0
        self._actuator_step: int | None = None
        self._stale_steps = max(1, round(self.actuator_timeout_s / self.step_s))
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._clock_wall = time.monotonic()
        self._rebase()
        self._period_steps = max(1, round(self.control_period_s / self.step_s))
        self._hold_step: int | None = self._period_steps if self.lockstep else None
        self._held_since: float | None = None
        self._got_command = False
        self._states_in_hold = 0
        self._resends = 0
        self.lockstep_timeouts = 0
        self.lockstep_ticks = 0

        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, 10)
        self.range_pub = self.create_publisher(Range, RANGE_TOPIC, SENSOR_QOS)
        self.alt_pub = self.create_publisher(PointStamped, SIM_ALTITUDE_TOPIC, COMMAND_QOS)
        self.create_subscription(JointState, ACTUATOR_TOPIC, self.on_actuator, COMMAND_QOS)
        if self.lockstep:
            self.create_subscription(Float64, COMMAND_TOPIC, self.on_command, COMMAND_QOS)
        self.timer = self.create_timer(self._period(), self.on_timer, clock=self._wall)
        add_parameter_callbacks(self, self.validate, self.apply)
        self.diagnostics = Diagnostics(self, self.status, rate_hz=1.0)
        self._publish_clock()
        self._publish_range()

    def _declare(self) -> None:
        self.params_file: str = declare(
            self, "params_file", "", "Blimp constants YAML; empty = shipped.", read_only=True
        )
        self.buoyancy: str = declare(
            self, "buoyancy", "", "Buoyancy preset of the blimp file; empty = its "
            "buoyancy.default (the shipped file: negative; also neutral).")  # fmt: skip
        self.buoyancy_trim_n: float = declare(
            self, "buoyancy_trim_n", 0.0, "Force added to the preset's buoyancy, N (up +).",
            low=-1.0, high=1.0,
        )  # fmt: skip
        self.disturbance_n: float = declare(
            self, "disturbance_n", 0.0, "Extra vertical force, N (up +).", low=-1.0, high=1.0
        )
        self.real_time_factor: float = declare(
            self, "real_time_factor", 1.0,
            "Simulated s per wall s; 0 = as fast as the loop answers (lockstep only).",
            low=0.0, high=100.0,
        )  # fmt: skip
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
        self.lockstep: bool = declare(
            self, "lockstep", False,
            "Hold the clock at each control tick until its command and actuator state arrive.",
            read_only=True,
        )  # fmt: skip
        self.control_period_s: float = declare(
            self, "control_period_s", load_pid_gains().dt,
            "Lockstep tick, s; default: dt_s of params/pid.yaml (the controller's period).",
            low=0.001, high=10.0, read_only=True,
        )  # fmt: skip
        self.lockstep_timeout_s: float = declare(
            self, "lockstep_timeout_s", 1.0,
            "Wall s a lockstep tick waits for its answer before it runs anyway.",
            low=0.001, high=60.0,
        )  # fmt: skip
        if self.real_time_factor == 0.0 and not self.lockstep:
            raise ConfigError("real_time_factor", None, "0 (unpaced) needs lockstep:=true")
        if 0.0 < self.real_time_factor < MIN_REAL_TIME_FACTOR:
            raise ConfigError("real_time_factor", None, _too_slow(self.real_time_factor))

    @property
    def sim_time_s(self) -> float:
        return self.steps * self.step_s

    @property
    def unpaced(self) -> bool:
        return self.real_time_factor == 0.0

    def _period(self) -> float:
        return UNPACED_POLL_S if self.unpaced else self.step_s / self.real_time_factor

    def _rebase(self) -> None:
        """Pace from now: the steps due are counted from this wall time and step."""
        self._base = (self._wall.now().nanoseconds * 1e-9, self.steps)
        self._mark = (time.monotonic(), self.steps)
        self.achieved_factor = math.nan

    def _apply_forces(self, preset_n: float) -> None:
        self.blimp.net_buoyancy_n = preset_n + self.buoyancy_trim_n
        self.blimp.disturbance_n = self.disturbance_n

    def _bad_actuator(self, reason: str) -> None:
        """Count and report a bad actuator_state; the caller ignores it (module docstring)."""
        self.bad_actuator_msgs += 1
        self._bad_actuator_window = (self._bad_actuator_window[0] + 1, reason)
        self.get_logger().warning(f"actuator_state {reason}; ignored", throttle_duration_sec=2.0)

    def on_actuator(self, msg: JointState) -> None:
        try:
            servo = msg.position[msg.name.index(SERVO_JOINT)]
            motor = msg.effort[msg.name.index(MOTOR_JOINT)]
        except (ValueError, IndexError):
            self._bad_actuator(f"without {SERVO_JOINT} position / {MOTOR_JOINT} effort: "
                               f"names {list(msg.name)}")  # fmt: skip
            return
        u_max = self.params.actuator.u_max_v
        if not (math.isfinite(servo) and math.isfinite(motor)):
            self._bad_actuator(f"not finite: {SERVO_JOINT} {servo} rad, {MOTOR_JOINT} {motor} V")
            return
        if motor < -EFFORT_TOLERANCE_V:
            self._bad_actuator(f"{MOTOR_JOINT} effort {motor:g} V outside [0, {u_max:g}] V")
            return
        if motor > u_max + EFFORT_TOLERANCE_V:
            # A finite effort above the plant's u_max is a voltage the H-bridge cannot put
            # on the motor (a motor node run with another u_max_v sends them): saturated,
            # as the rotor model does, and reported, not ignored.
            self.saturated_actuator_msgs += 1
            self._saturated_window = (self._saturated_window[0] + 1, motor)
            self.get_logger().warning(
                f"actuator_state {MOTOR_JOINT} effort {motor:g} V above the blimp's u_max "
                f"{u_max:g} V; saturated (is the motor's u_max_v the same?)",
                throttle_duration_sec=2.0,
            )
        if not -SERVO_TOLERANCE_RAD <= servo <= math.pi + SERVO_TOLERANCE_RAD:
            self._bad_actuator(f"{SERVO_JOINT} position {servo:g} rad outside [0, pi]")
            return
        deg = math.degrees(servo)
        # The sequencer reports its ends exactly; snap float round-off of rad <-> deg.
        for end in (0.0, 180.0):
            if abs(deg - end) < 1e-6:
                deg = end
        self.servo_deg, self.motor_v = deg, min(max(0.0, motor), u_max)
        self._actuator_step = self.steps
        if self._held_since is not None:
            self._states_in_hold += 1
            self._release_if_answered()

    def on_command(self, msg: Float64) -> None:
        """Lockstep: the controller's command for the held tick (its motor answer follows)."""
        if self._held_since is not None:
            self._got_command = True
            self._release_if_answered()

    def _states_needed(self) -> int:
        """STATES_PER_TICK, but 1 at the first tick: its /clock is the first the motor sees
        (lockstep publishes time only at the ticks), the jump that starts its simulated
        time, on which its output timer may not fire (measured: now and then only the
        command's answer came, "1 came ... at t = 0.10 s", a timeout and a 1 s stall)."""
        return STATES_PER_TICK if self.lockstep_ticks else 1

    def _release_if_answered(self) -> None:
        """The tick's command is in, and both motor states of the tick: see the module doc."""
        if self._got_command and self._states_in_hold >= self._states_needed():
            self._release()

    def _release(self, timed_out: bool = False) -> None:
        """The held tick is answered (or timed out): set the next hold and run on."""
        if timed_out:
            self.lockstep_timeouts += 1
            missing = " and ".join(
                w for w, got in (
                    ("motor_command", self._got_command),
                    (f"{self._states_needed()} actuator_states ({self._states_in_hold} came)",
                     self._states_in_hold >= self._states_needed()),
                ) if not got
            )  # fmt: skip
            self.get_logger().warning(
                f"lockstep: no {missing} within {self.lockstep_timeout_s:g} s at t = "
                f"{self.sim_time_s:.2f} s; ran on ({self.lockstep_timeouts} timeouts)",
                throttle_duration_sec=2.0,
            )  # fmt: skip
        self._held_since, self._got_command, self._states_in_hold = None, False, 0
        self._resends = 0
        self.lockstep_ticks += 1
        # The tick's altitude goes out now, not with its clock: a recorder stamps it with
        # the sim time it has seen, and by now it has long seen this tick's (the clock
        # came a whole controller round trip earlier), so it is logged at the tick.
        self._publish_altitude()
        self._hold_step = (self._hold_step or self.steps) + self._period_steps
        if self.unpaced:
            self._run(self._hold_step - self.steps)
        # paced: the timer catches up on the steps due during the hold (pacing is a ceiling)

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
        if self._held_since is not None:
            if time.monotonic() - self._held_since > self.lockstep_timeout_s:
                self._release(timed_out=True)
            elif time.monotonic() - self._clock_wall > HOLD_REPUBLISH_S:
                # Send the tick's clock again, 1 us later each time: rclpy's /clock readers
                # are best effort (a lost one leaves the tick unseen), and the same time
                # again is no clock jump, so it would not wake the nodes' ticks (timers.py).
                self._resends += 1
                self._publish_clock(1000 * self._resends)
            return
        if self.unpaced:
            self._run(MAX_CATCH_UP)  # the start; afterwards the answers drive the steps
            return
        wall0, step0 = self._base
        wall = self._wall.now().nanoseconds * 1e-9
        due = step0 + int((wall - wall0) * self.real_time_factor / self.step_s) - self.steps
        self._run(min(due, MAX_CATCH_UP))
        if due > MAX_CATCH_UP:  # too slow: drop the backlog instead of jumping later
            self._base = (wall, self.steps)

    def _run(self, n: int) -> None:
        """Up to ``n`` physics steps, stopping at a lockstep hold; then clock and altitude."""
        ran = 0
        while ran < n:
            if self._hold_step is not None and self.steps >= self._hold_step:
                break
            self._check_stale()
            self.blimp.step_applied(self.motor_v, self.servo_deg)
            self.steps += 1
            ran += 1
            if self.steps % self.range_every == 0:
                self._publish_range()
        held = self._hold_step is not None and self.steps >= self._hold_step
        # Lockstep publishes time only at the ticks, at every speed: the other nodes then see
        # the same sequence of clocks whether a period ran in one call or in ten.
        if ran and (held or self._hold_step is None):
            self._publish_clock()
            if self._hold_step is None:
                self._publish_altitude()  # lockstep: at the release (see _release)
        if held and self._held_since is None:
            self._held_since = time.monotonic()  # the tick's clock is out: wait for its answer

    def _publish_altitude(self) -> None:
        alt = PointStamped()
        alt.header.stamp = self._stamp()
        alt.header.frame_id = "world"
        alt.point.z = self.blimp.true_altitude
        self.alt_pub.publish(alt)

    def _stamp(self, extra_ns: int = 0) -> TimeMsg:
        sec, nanosec = divmod(round(self.sim_time_s * 1e9) + extra_ns, 1_000_000_000)
        return TimeMsg(sec=sec, nanosec=nanosec)

    def _publish_clock(self, extra_ns: int = 0) -> None:
        self.clock_pub.publish(ClockMsg(clock=self._stamp(extra_ns)))
        self._clock_wall = time.monotonic()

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
        """On-set: check; a buoyancy preset is read here, so that apply reads no file.

        Any exception (the file changed since the start, say) refuses the change through
        the guard of :func:`~blimp_snn_ros.common.add_parameter_callbacks`.
        """
        self._pending_preset_n = None
        for p in params:
            if p.name == "real_time_factor" and p.value == 0.0 and not self.lockstep:
                return refuse("real_time_factor 0 (unpaced) needs lockstep:=true")
            if p.name == "real_time_factor" and 0.0 < p.value < MIN_REAL_TIME_FACTOR:
                return refuse(_too_slow(p.value))
            if p.name == "buoyancy":
                try:
                    with named_file("params_file", self.params_file):
                        preset = load_blimp_params(self.params_file or None,
                                                   buoyancy=p.value or None)  # fmt: skip
                except ConfigError as exc:
                    return refuse(str(exc))
                self._pending_preset_n = preset.dynamics.net_buoyancy_n
        return accept()

    def apply(self, params: list[Parameter]) -> None:
        names = {p.name for p in params}
        for p in params:
            if p.name in ("buoyancy", "buoyancy_trim_n", "disturbance_n", "real_time_factor",
                          "paused", "lockstep_timeout_s"):  # fmt: skip
                setattr(self, p.name, p.value)
        if "buoyancy" in names and self._pending_preset_n is not None:
            self._preset_n, self._pending_preset_n = self._pending_preset_n, None
        if names & {"buoyancy", "buoyancy_trim_n", "disturbance_n"}:
            self._apply_forces(self._preset_n)
            self.get_logger().info(
                f"forces: buoyancy {self.blimp.net_buoyancy_n:+.4f} N, "
                f"disturbance {self.blimp.disturbance_n:+.4f} N"
            )
        if names & {"real_time_factor", "paused"}:
            self._rebase()
            old = self.timer  # (the new one first: a failed create leaves the old one running)
            self.timer = self.create_timer(self._period(), self.on_timer, clock=self._wall)
            old.cancel()
            self.destroy_timer(old)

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
            saturated_actuator_msgs=self.saturated_actuator_msgs,
            stale_actuator_events=self.stale_actuator_events,
            lockstep=self.lockstep,
        )
        if self.lockstep:
            values.update(lockstep_ticks=self.lockstep_ticks,
                          lockstep_timeouts=self.lockstep_timeouts)  # fmt: skip
        bad, reason = self._bad_actuator_window
        self._bad_actuator_window = (0, "")
        sat, effort = self._saturated_window
        self._saturated_window = (0, 0.0)
        if bad:
            return WARN, (f"{bad} bad actuator_state message{'s' if bad > 1 else ''} ignored "
                          f"since the last report (last: {reason})"), values  # fmt: skip
        if sat:
            return WARN, (f"{sat} actuator_state effort{'s' if sat > 1 else ''} above u_max "
                          f"{self.params.actuator.u_max_v:g} V saturated since the last report "
                          f"(last: {effort:g} V)"), values  # fmt: skip
        if self.paused:
            return OK, "paused", values
        if self.lockstep_timeouts:
            return WARN, (f"lockstep: {self.lockstep_timeouts} of {self.lockstep_ticks} ticks "
                          "timed out waiting for the command"), values  # fmt: skip
        if k > k0 and not self.unpaced and factor < 0.8 * self.real_time_factor:
            return WARN, f"running at {factor:.2f}x, asked {self.real_time_factor}x", values
        return OK, f"t = {self.sim_time_s:.1f} s", values


def main(args: list[str] | None = None) -> int:
    return run(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
