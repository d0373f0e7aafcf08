"""The ``motor`` node: motor command (V) -> servo and motor outputs, with a watchdog.

The command sequencing the real firmware does lives in the core
:class:`~blimp_snn_core.plants.actuator.ServoSequencer` (saturation, deadzone, servo
turn before thrust on a reversal, turn estimate since a hobby servo reports nothing); this
node advances it on the node clock, on every command (no added latency) and on a timer at
``output_rate_hz``, and hands the result to a backend:

* ``sim``: publishes ``actuator_state`` (sensor_msgs/JointState): joint ``servo`` with the
  estimated angle in ``position`` (rad, 0 up, pi down) and joint ``motor`` with the applied
  voltage in ``effort`` (V, >= 0). The ``sim`` node runs only the rotor physics on it, so
  the reversal wait is applied once, here.
* ``pwm``: Linux kernel PWM and a GPIO line through sysfs (:mod:`blimp_snn_core.drivers.pwm`).

Safety: no command for ``watchdog_timeout_s`` (node clock) acts as a 0 V command until the
next one arrives. The ``pwm`` backend keeps its watchdog, sequencer and output tick on the
steady clock whatever ``use_sim_time`` says: a real motor runs in real time, and on
simulated time a /clock that stopped (or never came, or a run-time switch to it) froze the
watchdog, so the last thrust stayed on the motors for good (measured: 2.0 V held 3 s after
commands and clock stopped, 2026-12-17). The ``sim`` backend follows the node clock, as the
simulated world it drives does; a non-finite command is taken as 0 V, counted, and turns the next
diagnostic WARN naming the commands since the last report; a failed output write
zeroes the motors (and reports ERROR); close() (shutdown, SIGINT/SIGTERM, or an exception
escaping the executor: common.run calls it in its ``finally``, before the context goes
down, so the sim backend's last 0 V state is published and acknowledged) zeroes and
disables them.
"""

from __future__ import annotations

import math
import time

from rclpy._rclpy_pybind11 import RCLError
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.plants import default_blimp_params
from blimp_snn_core.plants.actuator import ServoSequencer
from blimp_snn_ros.common import (
    ACTUATOR_TOPIC,
    COMMAND_QOS,
    COMMAND_TOPIC,
    ERROR,
    MOTOR_JOINT,
    OK,
    SERVO_JOINT,
    WARN,
    Diagnostics,
    QosWatch,
    accept,
    add_parameter_callbacks,
    declare,
    elapsed_s,
    run,
)
from blimp_snn_ros.timers import Ticker

BACKENDS = ("sim", "pwm")
WINDOW_BAD_SHOWN = 3
"""How many of the non-finite commands since the last diagnostic its message names."""
CLOSE_ACK_TIMEOUT_S = 1.0
"""How long close() waits for the subscribers to acknowledge the last 0 V state."""


class SimBackend:
    """Publishes the applied actuator state for the ``sim`` node."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.pub = node.create_publisher(JointState, ACTUATOR_TOPIC, COMMAND_QOS)

    def write(self, target_deg: float, angle_deg: float, motor_v: float) -> None:
        msg = JointState(
            name=[SERVO_JOINT, MOTOR_JOINT],
            position=[math.radians(angle_deg), 0.0],
            effort=[0.0, float(motor_v)],
        )
        msg.header.stamp = self.node.get_clock().now().to_msg()
        try:
            self.pub.publish(msg)
        except RCLError as exc:  # the context went down under us (not by our signals)
            self.node.get_logger().error(f"actuator_state not sent: {exc}")

    def zero(self) -> None:
        """Nothing to hold: the next write carries 0 V."""

    def close(self) -> None:
        """The last write (0 V) stands: wait (bounded) until every subscriber has it.

        A reliable publish is only queued; a process that exits at once can take its last
        message with it, and the simulator would hold the previous thrust.
        """
        try:
            self.pub.wait_for_all_acked(Duration(seconds=CLOSE_ACK_TIMEOUT_S))
        except RCLError:
            pass


class MotorNode(Node):
    """Watchdog + sequencer + backend; see the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("motor", **kwargs)
        try:
            self._declare()
        except ParameterException as exc:
            raise ConfigError("motor parameters", None, str(exc)) from exc
        if self.backend_name not in BACKENDS:
            raise ConfigError("backend", None, f"{self.backend_name!r} is not one of sim, pwm")
        if not self.deadzone_v < self.u_max_v:
            raise ConfigError("deadzone_v", None, f"{self.deadzone_v} must be below u_max_v "
                              f"({self.u_max_v}): no command would give thrust")  # fmt: skip
        self.seq = ServoSequencer(self.deadzone_v, self.u_max_v, self.servo_reversal_time_s)
        self.backend = SimBackend(self) if self.backend_name == "sim" else self._pwm()
        self.real_time = self.backend_name == "pwm"
        """Hardware: ages and ticks on the steady clock, never simulated time (module doc)."""
        self.command_v = 0.0
        self.last_command_s: float | None = None
        self.last_step_s = self._now()
        self.watchdog_tripped = False
        self.output_error = ""
        self.counts = dict(commands=0, bad_commands=0, watchdog_trips=0, output_errors=0)
        self._window_bad: list[float] = []
        """The first non-finite commands since the last diagnostic (the report names them)."""
        self._window_bad_count = 0
        self.qos_watch = QosWatch(self)
        self._command_topic = self.resolve_topic_name(COMMAND_TOPIC)
        watch = self.qos_watch.callbacks(self._command_topic, COMMAND_QOS)
        self.create_subscription(Float64, COMMAND_TOPIC, self.on_command, COMMAND_QOS,
                                 event_callbacks=watch)  # fmt: skip
        if self.real_time:
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.timer = self.create_timer(1.0 / self.output_rate_hz, self.on_timer, clock=steady)
        else:
            self.timer = Ticker(self, 1.0 / self.output_rate_hz, self.on_timer)
        self.diagnostics = Diagnostics(self, self.status, hardware_id=f"motor {self.backend_name}",
                                       timer=False)  # published by on_timer  # fmt: skip
        add_parameter_callbacks(self, lambda params: accept(), self.apply)
        self._output()

    def apply(self, params: list) -> None:
        """Post-set: ``watchdog_timeout_s``, the one run-time parameter (its range is the
        descriptor's, checked by rclpy), takes effect at the next output tick. Why it is
        writable: lengthening or shortening the safety timeout in flight (a slow link, a
        bench test) must not need a restart; an accepted value that stayed unused (as it
        did until 2026-12-17) told the caller a change was made that was not."""
        for p in params:
            if p.name == "watchdog_timeout_s":
                self.watchdog_timeout_s = float(p.value)
                self.get_logger().info(f"watchdog_timeout_s {self.watchdog_timeout_s:g} s")

    def _declare(self) -> None:
        def ro(name, default, text, **kw):
            return declare(self, name, default, text, read_only=True, **kw)

        self.backend_name: str = ro("backend", "sim", "Output backend.", choices=BACKENDS)
        self.watchdog_timeout_s: float = declare(
            self, "watchdog_timeout_s", 0.5, "No command this long zeroes thrust, s.",
            low=0.05, high=10.0,
        )  # fmt: skip
        self.output_rate_hz: float = ro(
            "output_rate_hz", 50.0, "Output update rate, Hz.", low=1.0, high=1000.0
        )
        self.deadzone_v: float = ro("deadzone_v", 0.1, "|u| below gives no thrust, V.",
                                    low=0.0, high=3.3)  # fmt: skip
        self.u_max_v: float = ro("u_max_v", 3.3, "Command saturation = full duty, V.",
                                 low=0.1, high=24.0)  # fmt: skip
        self.servo_reversal_time_s: float = ro(
            "servo_reversal_time_s", default_blimp_params().actuator.servo_reversal_time_s,
            "Servo 180-degree turn; thrust waits for it, s. Default: actuator."
            "servo_reversal_time_s of params/blimp.yaml (its one definition).",
            low=0.0, high=10.0,
        )  # fmt: skip
        self.sysfs_root: str = ro("sysfs_root", "/sys", "sysfs mount (pwm backend).")
        self.motor_pwm_chip: int = ro("motor_pwm_chip", 0, "pwmchip of the motors.",
                                      low=0, high=63)  # fmt: skip
        self.motor_channels: list[int] = list(
            ro("motor_channels", [0, 1], "PWM channels of motor A and motor B.")
        )
        self.motor_pwm_frequency_hz: float = ro(
            "motor_pwm_frequency_hz", 20000.0, "Motor PWM frequency, Hz.", low=10.0, high=1e5
        )
        self.servo_pwm_chip: int = ro("servo_pwm_chip", 1, "pwmchip of the servo.",
                                      low=0, high=63)  # fmt: skip
        self.servo_channel: int = ro("servo_channel", 0, "PWM channel of the servo.",
                                     low=0, high=63)  # fmt: skip
        self.servo_up_us: float = ro("servo_up_us", 1000.0, "Servo pulse for up thrust, us.",
                                     low=400.0, high=2600.0)  # fmt: skip
        self.servo_down_us: float = ro("servo_down_us", 2000.0, "Servo pulse for down, us.",
                                       low=400.0, high=2600.0)  # fmt: skip
        self.direction_gpio: int = ro("direction_gpio", -1, "GPIO line high for down thrust "
                                      "(global sysfs number); -1: none.",
                                      low=-1, high=4095)  # fmt: skip

    def _pwm(self):
        from blimp_snn_core.drivers.pwm import PwmBackend

        if len(self.motor_channels) != 2:
            got = self.motor_channels
            raise ConfigError("motor_channels", None, f"needs two channels, got {got}")
        used = [("motor A", self.motor_pwm_chip, self.motor_channels[0]),
                ("motor B", self.motor_pwm_chip, self.motor_channels[1]),
                ("the servo", self.servo_pwm_chip, self.servo_channel)]  # fmt: skip
        for k, (who, chip, ch) in enumerate(used):
            for other, chip2, ch2 in used[k + 1:]:
                if (chip, ch) == (chip2, ch2):  # (the later writer's period wins: 20 ms
                    # servo frames on a motor gave 0.125 % thrust for 50 %)
                    raise ConfigError(
                        "motor_channels" if other != "the servo" else "servo_channel", None,
                        f"{who} and {other} are both on pwmchip{chip} channel {ch}; each "
                        "needs its own channel")  # fmt: skip
        return PwmBackend(
            self.sysfs_root,
            motor_chip=self.motor_pwm_chip,
            motor_channels=(self.motor_channels[0], self.motor_channels[1]),
            motor_frequency_hz=self.motor_pwm_frequency_hz,
            servo_chip=self.servo_pwm_chip,
            servo_channel=self.servo_channel,
            servo_up_us=self.servo_up_us,
            servo_down_us=self.servo_down_us,
            direction_gpio=self.direction_gpio,
            u_max_v=self.u_max_v,
        )

    def _now(self) -> float:
        return time.monotonic() if self.real_time else elapsed_s(self)

    def on_command(self, msg: Float64) -> None:
        now = self._now()
        self.qos_watch.seen(self._command_topic)
        self._advance(now)
        u = float(msg.data)
        self.counts["commands"] += 1
        if not math.isfinite(u):
            self.counts["bad_commands"] += 1
            if len(self._window_bad) < WINDOW_BAD_SHOWN:
                self._window_bad.append(u)
            self._window_bad_count += 1
            self.get_logger().warning(f"command {u} V is not a number; 0 V applied",
                                      throttle_duration_sec=2.0)  # fmt: skip
            u = 0.0
        self.command_v, self.last_command_s = u, now
        if self.watchdog_tripped:
            self.watchdog_tripped = False
            self.get_logger().info("commands resumed")
        self.seq.step(self._effective(now), 0.0)  # the new command applies at once
        self._output()

    def on_timer(self) -> None:
        self._advance(self._now())
        self._output()
        self.diagnostics.maybe_publish()

    def _effective(self, now: float) -> float:
        """The command in force: 0 V before the first one and while the watchdog holds."""
        if self.last_command_s is None:
            return 0.0
        age = now - self.last_command_s
        if 0.0 <= age <= self.watchdog_timeout_s:
            return self.command_v
        if not self.watchdog_tripped:
            self.watchdog_tripped = True
            self.counts["watchdog_trips"] += 1
            self.get_logger().warning(f"watchdog: no command for {age:.2f} s; thrust zeroed")
        return 0.0

    def _advance(self, now: float) -> None:
        """Run the sequencer from the last update to ``now`` with the command in force."""
        dt = now - self.last_step_s
        self.last_step_s = now
        self.seq.step(self._effective(now), max(dt, 0.0))

    def _output(self) -> None:
        s = self.seq
        try:
            self.backend.write(s.target_angle_deg, s.servo_angle_deg, s.motor_v)
            self.output_error = ""
        except (OSError, ValueError) as exc:
            self.counts["output_errors"] += 1
            self.output_error = f"output failed: {exc}"
            self.get_logger().error(f"{self.output_error}; zeroing", throttle_duration_sec=2.0)
            self._zero()

    def _zero(self) -> None:
        try:
            self.backend.zero()
        except (OSError, ValueError) as exc:
            self.get_logger().error(f"could not zero the motors: {exc}")

    def close(self) -> None:
        """Shutdown: 0 V now, then the backend's off state."""
        self.command_v, self.last_command_s = 0.0, None
        self.seq.step(0.0, 0.0)
        try:
            self._output()  # the sim backend publishes: fails if the context is already down
        finally:
            try:
                self.backend.close()
            except (OSError, ValueError) as exc:
                self.get_logger().error(f"could not disable the outputs: {exc}")

    def status(self):
        s = self.seq
        state = dict(
            backend=self.backend_name,
            servo_angle_deg=round(s.servo_angle_deg, 1),
            direction="up" if s.target_direction > 0 else "down",
            motor_v=round(s.motor_v, 3),
            **self.counts,
        )
        bad, n_bad = self._window_bad, self._window_bad_count
        self._window_bad, self._window_bad_count = [], 0
        if self.output_error:
            return ERROR, self.output_error, state
        warnings = []
        if n_bad:
            shown = ", ".join(str(u) for u in bad) + (", ..." if n_bad > len(bad) else "")
            warnings.append(f"{n_bad} non-finite command{'s' if n_bad > 1 else ''} since the "
                            f"last report ({shown}), taken as 0 V")  # fmt: skip
        warnings += self.qos_watch.warnings()
        if self.watchdog_tripped:
            warnings.append(f"watchdog: no command for > {self.watchdog_timeout_s} s")
        elif self.last_command_s is None:
            warnings.append("no command yet")
        if warnings:
            return WARN, "; ".join(warnings), state
        return OK, f"{state['direction']} {s.motor_v:.2f} V", state


def main(args: list[str] | None = None) -> int:
    return run(MotorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
