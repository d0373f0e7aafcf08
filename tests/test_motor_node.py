"""The motor node on simulated time: deadzone, saturation, reversal, watchdog, shutdown, pwm."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from ros_harness import Harness  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from blimp_snn_core.drivers import pwm  # noqa: E402
from blimp_snn_core.errors import ConfigError  # noqa: E402
from blimp_snn_core.plants import Actuator, Rotor, ServoSequencer, default_blimp_params  # noqa: E402
from blimp_snn_ros.common import COMMAND_QOS  # noqa: E402
from blimp_snn_ros.nodes.motor import MotorNode  # noqa: E402


class Rig:
    def __init__(self, **params) -> None:
        self.h = Harness()
        self.node = self.h.add(MotorNode, **params)
        self.cmd = self.h.probe.create_publisher(Float64, "motor_command", COMMAND_QOS)
        self.states: list[tuple[float, float, float]] = []  # (t, servo deg, motor V)
        self.h.probe.create_subscription(JointState, "actuator_state", self._state, COMMAND_QOS)
        self.h.start()

    def _state(self, m: JointState) -> None:
        t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        self.states.append((t, math.degrees(m.position[0]), m.effort[1]))

    def command(self, u: float) -> None:
        """Publish ``u``; spin until the node has handled it and its state is back."""
        n = self.h.delivered(self.node, "motor_command")
        self.cmd.publish(Float64(data=u))
        self.h.wait_delivered(self.node, "motor_command", n + 1)
        self.h.settle()  # the actuator_state it published (reliable) reaches the probe

    def hold(self, u: float, seconds: float) -> None:
        """Send ``u`` every 0.1 s (the controller's rate) for ``seconds`` of sim time."""
        for _ in range(round(seconds / 0.1)):
            self.command(u)
            self.h.advance(0.1, step=0.02)

    def hold_wall(self, u: float, seconds: float) -> None:
        """Send ``u`` every 0.05 s of wall time for ``seconds``, simulated time held: the
        pwm backend runs on the steady clock (a real motor runs in real time)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.command(u)
            self.h.spin(0.05)

    @property
    def motor_v(self) -> float:
        return self.states[-1][2]


@pytest.fixture
def rig(request):
    r = Rig(**getattr(request, "param", {}))
    yield r
    r.h.close()


def test_sequencer_and_rotor_chained_are_the_core_actuator():
    p = default_blimp_params().actuator
    act, seq, rot = Actuator(p), ServoSequencer(p.deadzone_v, p.u_max_v,
                                                p.servo_reversal_time_s), Rotor(p)  # fmt: skip
    for k in range(400):
        u = 2.0 * math.sin(k / 30.0)
        assert act.step(u, 0.01) == rot.step(seq.step(u, 0.01), seq.servo_angle_deg, 0.01)


def test_command_inside_the_deadzone_gives_no_thrust(rig):
    rig.hold(0.05, 0.3)
    assert rig.motor_v == 0.0 and rig.node.seq.servo_angle_deg == 0.0


def test_command_saturates_at_u_max(rig):
    rig.hold(7.0, 0.3)
    assert rig.motor_v == pytest.approx(3.3)


def test_reversal_turns_the_servo_first_then_thrusts(rig):
    rig.hold(1.0, 0.3)
    assert rig.motor_v == pytest.approx(1.0)
    t_flip = rig.h.t
    rig.hold(-1.0, 1.0)
    after = [(t - t_flip, a, v) for t, a, v in rig.states if t > t_flip + 1e-6]
    off = [s for s in after if s[0] < 0.5 - 0.021]
    on = [s for s in after if s[0] > 0.5 + 0.021]
    assert off and all(v == 0.0 for _, _, v in off)  # thrust waits for the 0.5 s turn
    assert any(0 < a < 180 for _, a, _ in off)
    assert on and all(v == pytest.approx(1.0) and a == 180.0 for _, a, v in on)


def test_watchdog_zeroes_thrust_when_commands_stop(rig):
    rig.hold(2.0, 0.3)
    assert rig.motor_v == pytest.approx(2.0)
    rig.h.advance(0.4, step=0.02)
    assert rig.motor_v == pytest.approx(2.0)  # within the 0.5 s timeout
    rig.h.advance(0.3, step=0.02)
    assert rig.motor_v == 0.0 and rig.node.counts["watchdog_trips"] == 1
    _, message, _ = rig.node.status()
    assert "watchdog" in message
    rig.hold(2.0, 0.2)
    assert rig.motor_v == pytest.approx(2.0)  # commands resume thrust


@pytest.mark.parametrize("timeout_s", [0.2, 1.5])
def test_watchdog_timeout_set_at_run_time_takes_effect(rig, timeout_s):
    """``watchdog_timeout_s`` is writable: a set used to be accepted and ignored (the
    node kept the start-up 0.5 s), both when shortened for safety and when lengthened."""
    from rclpy.parameter import Parameter

    res = rig.node.set_parameters([Parameter("watchdog_timeout_s", value=timeout_s)])[0]
    assert res.successful, res.reason
    rig.hold(2.0, 0.3)
    below, above = timeout_s - 0.1, timeout_s + 0.1  # (the last command came 0.1 s back)
    rig.h.advance(below - 0.1, step=0.02)
    assert rig.motor_v == pytest.approx(2.0) and rig.node.counts["watchdog_trips"] == 0
    rig.h.advance(above - below, step=0.02)
    assert rig.motor_v == 0.0 and rig.node.counts["watchdog_trips"] == 1
    bad = rig.node.set_parameters([Parameter("watchdog_timeout_s", value=0.0)])[0]
    assert not bad.successful and rig.node.watchdog_timeout_s == timeout_s  # (range 0.05-10)


def test_non_finite_command_is_taken_as_zero(rig):
    rig.hold(2.0, 0.2)
    rig.command(math.nan)
    rig.h.advance(0.1)
    assert rig.motor_v == 0.0 and rig.node.counts["bad_commands"] == 1


def test_close_zeroes_thrust(rig):
    rig.hold(2.0, 0.2)
    assert rig.motor_v == pytest.approx(2.0)
    n = len(rig.states)
    rig.node.close()
    rig.h.spin_until(lambda: len(rig.states) > n, "the state close() publishes")
    assert rig.motor_v == 0.0


def fake_sysfs(root: Path, *, channels: dict[int, list[int]], gpio: int = 529) -> Path:
    """A /sys stand-in with exported PWM channels and a GPIO line, as the kernel makes them."""
    for chip, chans in channels.items():
        d = root / "class" / "pwm" / f"pwmchip{chip}"
        d.mkdir(parents=True)
        (d / "export").write_text("")
        for ch in chans:
            c = d / f"pwm{ch}"
            c.mkdir()
            for name in ("period", "duty_cycle", "enable"):
                (c / name).write_text("0")
    g = root / "class" / "gpio" / f"gpio{gpio}"
    g.mkdir(parents=True)
    (root / "class" / "gpio" / "export").write_text("")
    for name in ("direction", "value"):
        (g / name).write_text("")
    return root


def read(root: Path, chip: int, ch: int, name: str) -> str:
    return (root / "class" / "pwm" / f"pwmchip{chip}" / f"pwm{ch}" / name).read_text()


PWM = dict(backend="pwm", motor_pwm_chip=0, motor_channels=[0, 1], servo_pwm_chip=1,
           servo_channel=0, direction_gpio=529)  # fmt: skip


def test_pwm_backend_writes_duty_servo_pulse_and_direction(tmp_path):
    root = fake_sysfs(tmp_path, channels={0: [0, 1], 1: [0]})
    r = Rig(sysfs_root=str(root), **PWM)
    try:
        assert read(root, 0, 0, "period") == "50000" and read(root, 0, 0, "enable") == "1"
        r.hold(1.65, 0.2)
        assert read(root, 0, 0, "duty_cycle") == read(root, 0, 1, "duty_cycle") == "25000"
        assert read(root, 1, 0, "duty_cycle") == "1000000"  # 1000 us: push up
        r.hold_wall(-3.3, 0.8)  # (the 0.5 s servo turn, in real time)
        assert read(root, 1, 0, "duty_cycle") == "2000000"
        assert (root / "class/gpio/gpio529/value").read_text() == "1"
        assert read(root, 0, 0, "duty_cycle") == "50000"
        r.node.close()
        assert read(root, 0, 0, "duty_cycle") == "0" and read(root, 0, 0, "enable") == "0"
    finally:
        r.h.close()


def test_pwm_watchdog_runs_in_real_time_when_the_sim_clock_stops(tmp_path):
    """On simulated time the watchdog waited for /clock: with the clock stopped (the sim
    gone), the last 2.0 V stayed on the motors for good."""
    root = fake_sysfs(tmp_path, channels={0: [0, 1], 1: [0]})
    r = Rig(sysfs_root=str(root), **PWM)
    try:
        r.hold_wall(2.0, 0.2)
        assert read(root, 0, 0, "duty_cycle") == "30303"
        r.h.spin(1.0)  # no command, no /clock: 1 s of real time, watchdog 0.5 s
        assert read(root, 0, 0, "duty_cycle") == read(root, 0, 1, "duty_cycle") == "0"
        assert r.node.counts["watchdog_trips"] == 1
    finally:
        r.h.close()


def test_pwm_write_failure_zeroes_the_other_motor_and_reports_error(tmp_path):
    root = fake_sysfs(tmp_path, channels={0: [0, 1], 1: [0]})
    r = Rig(sysfs_root=str(root), **PWM)
    try:
        r.hold(2.0, 0.2)
        duty_a = root / "class/pwm/pwmchip0/pwm0/duty_cycle"
        duty_a.unlink()
        duty_a.mkdir()  # writing it now fails with IsADirectoryError
        r.hold(3.0, 0.1)
        assert r.node.counts["output_errors"] >= 1
        assert read(root, 0, 1, "duty_cycle") == "0"
        _, message, _ = r.node.status()
        assert message.startswith("output failed") and "duty_cycle" in message
    finally:
        duty_a.rmdir()
        r.h.close()


@pytest.mark.parametrize(
    "over, words",
    [({"servo_pwm_chip": 0, "servo_channel": 0}, "motor A and the servo are both on pwmchip0 "
      "channel 0"),
     ({"motor_channels": [1, 1]}, "motor A and motor B are both on pwmchip0 channel 1"),
     ({"servo_pwm_chip": 0, "servo_channel": 1}, "motor B and the servo")],
)  # fmt: skip
def test_pwm_channels_shared_by_two_outputs_are_refused_before_any_write(tmp_path, over,
                                                                         words):
    """The servo on a motor's channel overwrote that motor's period (20 ms servo frames):
    a 50 % command drove 0.125 % duty, without a word. Now refused at start, naming both
    and the channel, with nothing written to sysfs."""
    root = fake_sysfs(tmp_path, channels={0: [0, 1], 1: [0]})
    h = Harness()
    try:
        with pytest.raises(ConfigError, match=words):
            h.add(MotorNode, sysfs_root=str(root), **{**PWM, **over})
        assert read(root, 0, 0, "period") == read(root, 0, 1, "period") == "0"
    finally:
        h.close()


def test_pwm_missing_chip_names_the_path(tmp_path):
    root = fake_sysfs(tmp_path, channels={0: [0, 1]})
    h = Harness()
    try:
        with pytest.raises(ConfigError, match=r"pwmchip1: no such PWM chip"):
            h.add(MotorNode, sysfs_root=str(root), **PWM)
    finally:
        h.close()


def test_pwm_channel_that_never_appears_after_export_is_named(tmp_path, monkeypatch):
    monkeypatch.setattr(pwm, "EXPORT_WAIT_S", 0.1)
    root = fake_sysfs(tmp_path, channels={0: [0], 1: [0]})
    with pytest.raises(ConfigError, match=r"pwm1/enable: PWM channel did not appear"):
        pwm.PwmChannel(root, 0, 1, 50000)
    assert (root / "class/pwm/pwmchip0/export").read_text() == "1"


def test_a_channel_is_written_only_once_udev_made_it_writable(tmp_path, monkeypatch):
    """The kernel creates an exported channel's files root-owned and udev gives them to the
    gpio group a few ms later: written at once, the first start after each boot failed
    "Permission denied" (a non-root user in the group). The driver now waits for write
    access (within EXPORT_WAIT_S), then writes."""
    import os
    import threading

    root = fake_sysfs(tmp_path, channels={0: []})
    chip = root / "class/pwm/pwmchip0"
    writable = threading.Event()
    real_open = open

    def export_later(*_):  # the kernel: the channel's files appear, not yet writable
        c = chip / "pwm0"
        c.mkdir()
        for name in ("period", "duty_cycle", "enable"):
            (c / name).write_text("0")
        threading.Timer(0.05, writable.set).start()  # udev's chgrp, 50 ms later

    def fake_open(path, mode="r", *a, **kw):
        p = Path(path)
        if p == chip / "export" and "w" in mode:
            export_later()
        elif p.parent == chip / "pwm0" and "w" in mode and not writable.is_set():
            raise PermissionError(13, "Permission denied", str(p))
        return real_open(path, mode, *a, **kw)

    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, m, **kw: (
        writable.is_set() if Path(p).parent == chip / "pwm0" and m == os.W_OK
        else real_access(p, m, **kw)))
    monkeypatch.setattr("builtins.open", fake_open)
    ch = pwm.PwmChannel(root, 0, 0, 50000)  # (raised ConfigError "Permission denied")
    assert read(root, 0, 0, "period") == "50000" and read(root, 0, 0, "enable") == "1"
    ch.set_fraction(0.5)
    assert read(root, 0, 0, "duty_cycle") == "25000"
