"""The lidar node end to end: real TFmini S bytes through a pseudo-terminal to Range messages.

Each test gets a fresh rclpy Context, the process a unique domain id, and the node a unique
namespace, so parallel test runs on one machine never see each other's ranges.
"""

from __future__ import annotations

import math
import os
import select
import signal
import struct
import subprocess
import sys
import time
import tty
from collections.abc import Callable
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Range  # noqa: E402

from blimp_snn_core.errors import ConfigError  # noqa: E402
from blimp_snn_ros.common import ERROR, WARN  # noqa: E402
from blimp_snn_ros.nodes.lidar import LidarNode  # noqa: E402

DOMAIN_ID = 150 + os.getpid() % 50
NAMESPACE = f"/lidar_test_{os.getpid()}"
TOPIC = f"{NAMESPACE}/range"
TIMEOUT_S = 10.0  # generous: a loaded 2-core machine
PROBE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
"""Matches the node's best-effort publisher; deep, so a burst of frames is not cut to 5."""


def frame(dist_cm: int, strength: int = 500, temp_raw: int = 2256) -> bytes:
    body = b"\x59\x59" + struct.pack("<hHH", dist_cm, strength, temp_raw)
    return body + bytes([sum(body) & 0xFF])


class Pty:
    """A pseudo-terminal standing in for the sensor: write frames to it, read what it was sent."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def read(self, n: int, timeout: float = TIMEOUT_S) -> bytes:
        """Read until ``n`` bytes arrived or ``timeout`` passed."""
        out, deadline = b"", time.monotonic() + timeout
        while len(out) < n and (left := deadline - time.monotonic()) > 0:
            if select.select([self.master], [], [], left)[0]:
                out += os.read(self.master, n - len(out))
        return out

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class Harness:
    """One context, the node under test and a probe node collecting ranges and diagnostics."""

    def __init__(self) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN_ID)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.probe = rclpy.create_node("lidar_probe", context=self.ctx)
        self.ranges: list[Range] = []
        self.diags: list[DiagnosticStatus] = []
        self.probe.create_subscription(Range, TOPIC, self.ranges.append, PROBE_QOS)
        self.probe.create_subscription(DiagnosticArray, "/diagnostics", self._diag, 10)
        self.executor.add_node(self.probe)
        self.node: LidarNode | None = None
        self.ptys: list[Pty] = []

    def _diag(self, msg: DiagnosticArray) -> None:
        port = self.node.port if self.node else None
        self.diags += [s for s in msg.status if s.hardware_id == f"tfmini_s {port}"]

    def start(self, port: str, **params: object) -> LidarNode:
        overrides = [Parameter("port", value=port)]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.node = LidarNode(
            context=self.ctx, namespace=NAMESPACE, parameter_overrides=overrides
        )
        self.executor.add_node(self.node)
        return self.node

    def pty(self) -> Pty:
        p = Pty()
        self.ptys.append(p)
        return p

    def spin_until(self, done: Callable[[], bool], timeout: float = TIMEOUT_S) -> bool:
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def connected(self) -> bool:
        return self.spin_until(lambda: self.node.connected)

    def diag_where(self, pred: Callable[[DiagnosticStatus], bool]) -> DiagnosticStatus:
        """Wait for a diagnostic published from now on that satisfies ``pred``."""
        start = len(self.diags)
        found: list[DiagnosticStatus] = []

        def done() -> bool:
            found[:] = [d for d in self.diags[start:] if pred(d)]
            return bool(found)

        assert self.spin_until(done), f"no matching diagnostic; last: {self.diags[-1:]}"
        return found[0]

    def close(self) -> None:
        if self.node is not None:
            self.node.close()
            self.node.destroy_node()
        self.probe.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.ctx)
        for p in self.ptys:
            p.close()


def values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def is_valid(msg: Range) -> bool:
    return msg.min_range <= msg.range <= msg.max_range


@pytest.fixture
def h():
    harness = Harness()
    yield harness
    harness.close()


def test_valid_frames_become_range_messages(h):
    sensor = h.pty()
    node = h.start(sensor.path)
    assert h.connected()
    assert sensor.read(1, timeout=0.3) == b"", "no configuration asked for: nothing is sent"
    before = node.get_clock().now().nanoseconds
    sensor.write(frame(123) + frame(456, 1000) + frame(789))
    assert h.spin_until(lambda: len(h.ranges) >= 3)
    assert [round(m.range, 3) for m in h.ranges] == [1.23, 4.56, 7.89]
    m = h.ranges[0]
    assert m.radiation_type == Range.INFRARED
    assert m.field_of_view == pytest.approx(math.radians(2.0), rel=1e-6)
    assert (m.min_range, m.max_range) == (pytest.approx(0.1), pytest.approx(12.0))
    assert m.variance == pytest.approx(0.06**2)
    assert m.header.frame_id == "lidar_link"
    stamp_ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
    assert before <= stamp_ns <= node.get_clock().now().nanoseconds
    [info] = h.probe.get_publishers_info_by_topic(TOPIC)
    assert info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert node.parser.frames == 3 and node.parser.bytes_discarded == 0


def test_bad_frames_are_counted_and_never_published_as_valid(h):
    sensor = h.pty()
    node = h.start(sensor.path, frame_id="tfmini")
    assert h.connected()
    corrupt = frame(150)[:-1] + b"\x00"
    truncated = frame(160)[:6]
    invalid = [frame(5), frame(1300), frame(-1), frame(-2), frame(-4), frame(200, 50)]
    invalid.append(frame(200, 65535))
    sensor.write(b"\x00\x13" + corrupt + truncated + b"".join(invalid) + frame(250))
    assert h.spin_until(lambda: any(is_valid(m) for m in h.ranges))
    assert [m.range for m in h.ranges if is_valid(m)] == [pytest.approx(2.5)]
    bad = [m.range for m in h.ranges if not is_valid(m)]
    assert len(bad) == len(invalid)
    assert [r for r in bad if not math.isnan(r)] == [-math.inf, math.inf, math.inf, math.inf]
    assert [i for i, r in enumerate(bad) if math.isnan(r)] == [3, 4, 6]  # -2, -4, 65535
    assert all(m.header.frame_id == "tfmini" for m in h.ranges)
    p = node.parser
    assert (p.frames, p.invalid, p.checksum_errors) == (len(invalid) + 1, len(invalid), 2)
    status = h.diag_where(lambda d: values(d)["frames"] == str(p.frames))
    v = values(status)
    assert v["checksum_errors"] == "2" and v["invalid_readings"] == str(len(invalid))
    assert v["bytes_discarded"] == str(p.bytes_discarded) == "17"  # 2 + 9 + 6
    assert v["connected"] == "yes" and v["port"] == sensor.path
    assert {"frames_per_s", "invalid_fraction"} <= v.keys()

    # run-time switch: invalid readings are then not published at all
    ok = node.set_parameters([Parameter("publish_invalid", value=False)])[0]
    assert ok.successful
    h.ranges.clear()
    frames_before = p.frames
    sensor.write(frame(5) + frame(-1) + frame(300))
    assert h.spin_until(lambda: len(h.ranges) >= 1 and p.frames == frames_before + 3)
    h.spin_until(lambda: False, timeout=0.2)  # anything else published would have arrived
    assert [round(m.range, 3) for m in h.ranges] == [3.0]
    assert p.invalid == len(invalid) + 2
    assert not node.set_parameters([Parameter("frame_id", value=" ")])[0].successful
    assert not node.set_parameters([Parameter("port", value="/dev/null")])[0].successful


def test_high_invalid_rate_warns(h):
    sensor = h.pty()
    h.start(sensor.path)
    assert h.connected()
    sensor.write(frame(123) + frame(-1) * 9)
    status = h.diag_where(lambda d: d.level == WARN and "invalid" in d.message)
    assert "weak signal" in status.message


def test_port_vanishing_and_returning(h, tmp_path):
    link = tmp_path / "tfmini"
    link.symlink_to(tmp_path / "nothing-yet")
    node = h.start(str(link), reconnect_period_s=0.1)
    status = h.diag_where(lambda d: d.level == ERROR)
    assert str(link) in status.message and values(status)["connected"] == "no"

    first = h.pty()
    repoint(link, first.path)
    assert h.connected()
    status = h.diag_where(lambda d: d.level == WARN)
    assert "no frames" in status.message and str(link) in status.message
    first.write(frame(111))
    assert h.spin_until(lambda: len(h.ranges) == 1)

    first.close()  # unplug
    status = h.diag_where(lambda d: d.level == ERROR)
    assert str(link) in status.message and values(status)["connected"] == "no"
    assert node._thread.is_alive()

    second = h.pty()
    repoint(link, second.path)
    assert h.connected()
    second.write(frame(222))
    assert h.spin_until(lambda: len(h.ranges) == 2)
    assert h.ranges[-1].range == pytest.approx(2.22)
    assert h.diag_where(lambda d: d.level != ERROR)


def repoint(link: Path, target: str) -> None:
    tmp = link.with_suffix(".new")
    tmp.symlink_to(target)
    tmp.replace(link)


def test_startup_configuration_writes_exact_command_bytes(h):
    sensor = h.pty()
    node = h.start(sensor.path, frame_rate_hz=100, save_settings=True)
    expected = bytes.fromhex("5A 06 03 64 00 C7") + bytes.fromhex("5A 04 11 6F")
    assert sensor.read(len(expected)) == expected
    # the sensor answers; responses are recognised, not counted as garbage
    sensor.write(bytes.fromhex("5A 06 03 64 00 C7 5A 05 11 00 70") + frame(123))
    assert h.spin_until(lambda: len(h.ranges) == 1)
    assert node.parser.responses == 2 and node.parser.bytes_discarded == 0

    assert node.set_parameters([Parameter("frame_rate_hz", value=250)])[0].successful
    expected = bytes.fromhex("5A 06 03 FA 00 5D") + bytes.fromhex("5A 04 11 6F")
    assert sensor.read(len(expected)) == expected
    assert not node.set_parameters([Parameter("frame_rate_hz", value=2000)])[0].successful


def test_readings_in_flight_when_a_signal_shuts_down_are_dropped_quietly(h):
    # SIGINT/SIGTERM shut the context down from rclpy's signal thread, possibly while a
    # callback is publishing; that publish must not turn a clean exit into a traceback
    sensor = h.pty()
    node = h.start(sensor.path)
    assert h.connected()
    sensor.write(frame(123))
    assert h.spin_until(lambda: len(h.ranges) == 1)
    node._inbox.append((node.get_clock().now(), node.parser.feed(frame(124))[0]))
    rclpy.try_shutdown(context=h.ctx)
    node._drain()  # raised RCLError "publisher's context is invalid" before the guard
    assert not node._inbox


def test_bad_parameter_is_a_config_error_naming_it(h):
    with pytest.raises(ConfigError, match="baud"):
        h.start("/dev/null", baud=5)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_console_script_exits_0_on_signal(sig):
    sensor = Pty()
    exe = Path(sys.executable).parent / "lidar"
    env = {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN_ID)}  # keep the wheels' bootstrap vars
    cmd = [str(exe), "--ros-args", "-p", f"port:={sensor.path}", "-p", "frame_rate_hz:=100"]
    cmd += ["-r", f"__ns:={NAMESPACE}_sub"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        # the configuration command on the pty proves the node is up and owns the port
        assert sensor.read(6, timeout=30.0) == bytes.fromhex("5A 06 03 64 00 C7")
        sensor.write(frame(123) * 5)
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=15.0)
        assert proc.returncode == 0, out.decode(errors="replace")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        sensor.close()
