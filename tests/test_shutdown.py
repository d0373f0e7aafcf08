"""Clean stops: random SIGINT/SIGTERM under traffic, zero thrust on stop, bad ROS arguments."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from ros_harness import DOMAIN_ID  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from shutdown_stress import stress  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from test_motor_node import PWM, fake_sysfs, read  # noqa: E402

from blimp_snn_ros.common import COMMAND_QOS, EXECUTOR_ENV, EXECUTORS  # noqa: E402

NODES = ("lidar", "controller", "motor", "sim", "setpoint", "recorder")


def exe(name: str) -> str:
    return str(Path(sys.executable).parent / name)


@pytest.mark.slow
def test_thirty_random_stops_under_sim_time_traffic_are_all_clean(capsys):
    stops = stress(30, seed=int(os.environ.get("BLIMP_STRESS_SEED", "1")), log=sys.stdout)
    bad = [s for s in stops if not s.clean]
    assert len(stops) >= 30
    assert {s.node for s in stops} == set(NODES)
    assert not bad, capsys.readouterr().out


class MotorProcess:
    """The motor console script on wall time, fed 2 V commands by an in-test probe."""

    def __init__(self, *params: str, executor: str = "") -> None:
        from rclpy.executors import SingleThreadedExecutor

        self.ns = f"/motor_stop_{os.getpid()}_{time.monotonic_ns() % 10**6}"
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN_ID)
        self.probe = rclpy.create_node("probe", namespace=self.ns, context=self.ctx)
        self.cmd = self.probe.create_publisher(Float64, "motor_command", COMMAND_QOS)
        self.efforts: list[float] = []
        self.probe.create_subscription(
            JointState, "actuator_state", lambda m: self.efforts.append(m.effort[1]), COMMAND_QOS
        )
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.probe)
        argv = [exe("motor"), "--ros-args", "-r", f"__ns:={self.ns}"]
        for p in params:
            argv += ["-p", p]
        env = {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN_ID)}
        if executor:
            env[EXECUTOR_ENV] = executor
        self.proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT)  # fmt: skip

    def drive_until(self, cond, timeout: float = 30.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.cmd.publish(Float64(data=2.0))
            for _ in range(5):
                self.ex.spin_once(timeout_sec=0.01)
            if cond():
                return True
        return False

    def stop(self, sig: int) -> str:
        self.proc.send_signal(sig)
        out, _ = self.proc.communicate(timeout=15.0)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.02)
        return out.decode(errors="replace")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.ex.shutdown()
        self.probe.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.mark.parametrize("executor", EXECUTORS)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_sim_backend_last_actuator_state_after_a_signal_is_zero_volts(sig, executor):
    """Both executors: the flag handler, spin_once slices and close() in a valid context."""
    m = MotorProcess("backend:=sim", "servo_reversal_time_s:=0.0", executor=executor)
    try:
        assert m.drive_until(lambda: bool(m.efforts) and m.efforts[-1] > 1.5)
        out = m.stop(sig)
        assert m.proc.returncode == 0, out
        assert "Traceback" not in out
        assert m.efforts[-1] == 0.0
    finally:
        m.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_pwm_backend_after_a_signal_writes_zero_duty_and_disables(sig, tmp_path):
    root = fake_sysfs(tmp_path, channels={0: [0, 1], 1: [0]})
    params = [f"{k}:={v}" if not isinstance(v, list) else f"{k}:={v}".replace(" ", "")
              for k, v in PWM.items()]  # fmt: skip
    m = MotorProcess(*params, f"sysfs_root:={root}", "servo_reversal_time_s:=0.0")
    try:
        assert m.drive_until(lambda: read(root, 0, 0, "duty_cycle") not in ("", "0"))
        out = m.stop(sig)
        assert m.proc.returncode == 0, out
        for ch in (0, 1):
            assert read(root, 0, ch, "duty_cycle") == "0"
            assert read(root, 0, ch, "enable") == "0"
    finally:
        m.close()


def test_an_unknown_executor_exits_2_naming_the_variable():
    env = {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN_ID), EXECUTOR_ENV: "multi"}
    r = subprocess.run([exe("setpoint")], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    ours = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(ours) == 1 and EXECUTOR_ENV in ours[0] and "'multi'" in ours[0], r.stderr


BAD_YAML = "{node}:\n  ros__parameters:\n    stale_timeout_s: [unclosed\n"


@pytest.mark.parametrize("node", NODES)
def test_every_node_exits_2_naming_ros_arguments_it_cannot_parse(node, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(BAD_YAML.format(node=node))
    env = {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN_ID)}
    for args, named in ((["-p", "mode:="], "mode:="), (["--params-file", str(bad)], str(bad))):
        r = subprocess.run([exe(node), "--ros-args", *args], env=env, capture_output=True,
                           text=True, timeout=60)  # fmt: skip
        assert r.returncode == 2, r.stdout + r.stderr
        ours = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
        assert len(ours) == 1 and named in ours[0], r.stderr
        assert "Traceback" not in r.stderr


def test_sim_treats_a_stale_actuator_state_as_zero_effort():
    """One 3.3 V state, then silence: thrust for actuator_timeout_s only, as an ESC."""
    from test_sim_node import Rig

    rig = Rig(real_time_factor=20.0, actuator_timeout_s=0.5)
    try:
        rig.act.publish(JointState(name=["servo", "motor"], position=[0.0, 0.0],
                                   effort=[0.0, 3.3]))  # fmt: skip
        end = time.monotonic() + 10.0
        while rig.node.stale_actuator_events == 0 and time.monotonic() < end:
            rig.spin(0.01)
        assert rig.node.stale_actuator_events == 1
        held = rig.node.steps - rig.node._actuator_step  # steps of 0.01 s
        assert 50 < held <= 50 + 21  # zeroed at the first step past 0.5 s (+ one catch-up)
        assert rig.node.motor_v == 0.0
        assert rig.node.status()[2]["stale_actuator_events"] == 1
        assert not math.isnan(rig.alt[-1])
    finally:
        rig.close()
