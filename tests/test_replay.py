"""``blimp-snn replay``: timing and /clock without ROS; republishing over ROS 2; clean exits."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from blimp_snn_core.records.replay import Item, events, offered_qos, play, topic_qos

rclpy = pytest.importorskip("rclpy")

from flight_files import ROSBAG2_QOS, pid_flight, write_flight  # noqa: E402

MS = 1_000_000


def items(*times_ms: int) -> list[Item]:
    return [Item(t * MS, "/x", "std_msgs/msg/Float64", bytes([k])) for k, t in enumerate(times_ms)]


def test_clock_ticks_fill_gaps_and_lead_every_message():
    evs = list(events(items(0, 5, 40), clock_period_ns=10 * MS))
    got = [(e.t_ns // MS, e.item is not None) for e in evs]
    assert got == [(0, False), (0, True), (5, False), (5, True), (15, False), (25, False),
                   (35, False), (40, False), (40, True)]  # fmt: skip


def test_loop_keeps_time_increasing_across_passes():
    evs = events(items(0, 30), clock_period_ns=10 * MS, loop=True)
    times = [next(evs).t_ns for _ in range(20)]
    assert times == sorted(times) and times[-1] > 60 * MS


def test_play_scales_recording_time_by_the_rate():
    now = [0.0]
    sent: list[tuple[float, int]] = []
    n, stopped = play(
        events(items(0, 1000, 3000), clock_period_ns=None), rate=2.0,
        publish=lambda it: sent.append((now[0], it.log_ns)), publish_clock=lambda t: None,
        stop=lambda: False, clock=lambda: now[0], sleep=lambda s: now.__setitem__(0, now[0] + s),
    )  # fmt: skip
    assert n == 3 and not stopped
    assert [round(t, 6) for t, _ in sent] == [0.0, 0.5, 1.5]


def test_qos_is_the_contract_else_the_recorded_offers():
    assert topic_qos("/range", {}) == {"reliability": "best_effort", "durability": "volatile",
                                       "depth": 5}  # fmt: skip
    assert topic_qos("/altitude_setpoint", {})["durability"] == "transient_local"
    assert topic_qos("/controller/snn_i", {})["reliability"] == "reliable"
    assert topic_qos("/camera", {"offered_qos_profiles": ROSBAG2_QOS}) == {
        "reliability": "best_effort", "durability": "volatile", "depth": 7}
    numeric = "- history: 1\n  depth: 3\n  reliability: 1\n  durability: 1\n"
    assert offered_qos(numeric) == {"reliability": "reliable", "durability": "transient_local",
                                    "depth": 3}  # fmt: skip
    assert topic_qos("/other", {"offered_qos_profiles": "[]"})["depth"] == 10


def _replay(path: Path, domain: int, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    cmd = [sys.executable, "-m", "blimp_snn_ros.cli", "replay", str(path), *extra]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip


def test_replay_republishes_the_flight_with_clock_and_exits_cleanly(tmp_path):
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Range
    from std_msgs.msg import Float64

    from blimp_snn_ros.common import COMMAND_QOS, SENSOR_QOS, SETPOINT_QOS

    spec = pid_flight(0, 20.0)
    path = write_flight(tmp_path / "flight.mcap", spec, true_altitude=False)
    domain = 120 + os.getpid() % 90
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("replay_probe", context=ctx)
    got: dict[str, list] = {"range": [], "setpoint": [], "cmd": [], "clock": []}
    node.create_subscription(Range, "/range", got["range"].append, SENSOR_QOS)
    node.create_subscription(Float64, "/altitude_setpoint", got["setpoint"].append, SETPOINT_QOS)
    node.create_subscription(Float64, "/motor_command",
                             lambda m: got["cmd"].append((time.monotonic(), m.data)), COMMAND_QOS)
    node.create_subscription(Clock, "/clock", got["clock"].append, 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    procs = []
    try:
        p = _replay(path, domain, "--rate", "4", "--delay", "4", "--topics", "range",
                    "/altitude_setpoint", "motor_command")  # fmt: skip
        procs.append(p)
        deadline = time.monotonic() + 30
        while p.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
        settle = time.monotonic() + 5.0  # let in-flight messages land on a loaded machine
        while len(got["cmd"]) < spec.command.size and time.monotonic() < settle:
            ex.spin_once(timeout_sec=0.02)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.01)
        out, err = p.communicate(timeout=10)
        assert p.returncode == 0, err
        assert "done: published" in out
        assert [m.data for m in got["setpoint"]] == [0.8, 1.3, 0.6]
        assert [v for _, v in got["cmd"]] == spec.command.tolist()  # all, in order, exact
        span = got["cmd"][-1][0] - got["cmd"][0][0]
        recorded = float(spec.t_ctl[-1] - spec.t_ctl[0])
        assert span == pytest.approx(recorded / 4, rel=0.3)  # original timing / rate
        clock = [c.clock.sec + c.clock.nanosec * 1e-9 for c in got["clock"]]
        assert clock == sorted(clock) and clock[-1] == pytest.approx(spec.t_ctl[-1], abs=0.02)
        assert len(got["range"]) > 100

        p = _replay(path, domain, "--loop", "--rate", "2", "--delay", "0")  # all topics
        procs.append(p)
        time.sleep(0.5)
        deadline = time.monotonic() + 20
        n0 = len(got["cmd"])
        while len(got["cmd"]) < n0 + 5 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert len(got["cmd"]) >= n0 + 5
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=10)
        assert p.returncode == 0 and "stopped: published" in out, err
    finally:
        for q in procs:
            if q.poll() is None:
                q.kill()
                q.wait()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_replay_errors_name_the_file_and_topic(tmp_path, capsys):
    from blimp_snn_ros.cli import main

    png = tmp_path / "plot.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n")
    assert main(["replay", str(png)]) == 2
    assert "not an MCAP file (a PNG image)" in capsys.readouterr().err
    path = write_flight(tmp_path / "f.mcap", pid_flight(0, 5.0))
    assert main(["replay", str(path), "--topics", "/nope"]) == 2
    err = capsys.readouterr().err
    assert "/nope not in the recording" in err and str(path) in err
    assert main(["replay", str(path), "--rate", "0"]) == 2
    for flag, bad in (("--delay", "nan"), ("--delay", "-5"), ("--delay", "1e400"),
                      ("--clock-period", "inf"), ("--clock-period", "nan"),
                      ("--clock-period", "1e-300")):  # fmt: skip
        capsys.readouterr()
        assert main(["replay", str(path), flag, bad]) == 2, (flag, bad)
        assert flag in capsys.readouterr().err
    capsys.readouterr()
    import os

    old_domain = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = "999"
    try:  # (Fast DDS ended the process with exit 1 at the first node)
        assert main(["replay", str(path)]) == 2
        assert "ROS_DOMAIN_ID: 999: need 0-232" in capsys.readouterr().err
    finally:
        if old_domain is None:
            del os.environ["ROS_DOMAIN_ID"]
        else:
            os.environ["ROS_DOMAIN_ID"] = old_domain
    for ros_args in (["-r", "__ns:=bad//ns"], ["--log-level", "nonsense"]):
        assert main(["replay", str(path), "--ros-args", *ros_args]) == 2, ros_args
        err = capsys.readouterr().err
        assert "error: ROS arguments: --ros-args " in err and "Traceback" not in err, err


def test_a_second_flight_in_the_file_is_not_replayed_interleaved(tmp_path):
    """Sorted by log time, two flights of one file (the clock restarted while recording)
    were replayed interleaved; the first is replayed, the rest named in a note."""
    from blimp_snn_core.records.replay import load_recording

    alone = load_recording(write_flight(tmp_path / "a.mcap", pid_flight(0, 20.0)))
    both = load_recording(write_flight(tmp_path / "b.mcap", pid_flight(0, 20.0),
                                       then=pid_flight(1, 10.0)))  # fmt: skip
    assert [(m.log_ns, m.topic, m.data) for m in both.items] == [
        (m.log_ns, m.topic, m.data) for m in alone.items]
    assert alone.notes == [] and len(both.notes) == 1 and "goes back" in both.notes[0]
