"""MCAP writing in rosbag2's conventions: round trips, file layout, crash safety. No ROS graph."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("mcap_ros2")

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64

from blimp_snn_core.records import bag
from blimp_snn_ros.common import SENSOR_QOS, SETPOINT_QOS


def _range() -> Range:
    m = Range(radiation_type=Range.INFRARED, field_of_view=0.035, min_range=0.1, max_range=12.0,
              range=1.25, variance=0.0036)
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = 17, 250_000_000, "lidar_link"
    return m


def _joint_state() -> JointState:
    m = JointState(name=["servo", "thrust"], position=[3.14159, 0.0], velocity=[0.5, 0.0],
                   effort=[0.0, -2.5])
    m.header.stamp.sec = 3
    return m


def _diagnostics() -> DiagnosticArray:
    st = DiagnosticStatus(level=DiagnosticStatus.WARN, name="lidar", message="noisy",
                          hardware_id="/dev/serial0",
                          values=[KeyValue(key="frames_per_s", value="99")])
    return DiagnosticArray(status=[st, DiagnosticStatus(name="motor")])


CONTRACT_MESSAGES = {
    "/range": _range(),
    "/altitude_setpoint": Float64(data=1.5),
    "/motor_command": Float64(data=-2.75),
    "/actuator_state": _joint_state(),
    "/diagnostics": _diagnostics(),
}


def assert_same(want: object, got: object, where: str = "msg") -> None:
    """A ROS message equals its mcap-ros2-support decoding, field by field (float32 approx)."""
    fields = getattr(want, "get_fields_and_field_types", None)
    if fields is not None:
        for name in fields():
            assert_same(getattr(want, name), getattr(got, name), f"{where}.{name}")
    elif isinstance(want, bytes):  # a `byte` field: bytes in rclpy, int when decoded
        assert list(want) == ([got] if isinstance(got, int) else list(got)), where
    elif isinstance(want, str):
        assert want == got, where
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=1e-6), where
    elif hasattr(want, "__len__"):  # list, array.array
        assert len(want) == len(got), where
        for i, (w, g) in enumerate(zip(want, got, strict=True)):
            assert_same(w, g, f"{where}[{i}]")
    else:
        assert want == got, where


def _write_contract(path: Path) -> None:
    with bag.BagWriter(path, serialize=serialize_message) as b:
        for i, (topic, msg) in enumerate(CONTRACT_MESSAGES.items()):
            qos = [SETPOINT_QOS] if topic == "/altitude_setpoint" else [SENSOR_QOS]
            b.write_message(topic, msg, 1_000_000_000 + i, offered_qos=qos)


def test_each_contract_type_round_trips_through_mcap_ros2(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write_contract(path)
    got = list(bag.read_messages(path))
    assert [m.topic for m in got] == list(CONTRACT_MESSAGES)
    assert [m.log_time_ns for m in got] == [1_000_000_000 + i for i in range(len(got))]
    for m in got:
        assert_same(CONTRACT_MESSAGES[m.topic], m.message, m.topic)
    rng = got[0].message
    assert rng.header.frame_id == "lidar_link" and rng.header.stamp.nanosec == 250_000_000
    assert rng.variance == pytest.approx(0.0036) and rng.range == pytest.approx(1.25)


def test_payload_is_the_bytes_ros_puts_on_the_wire(tmp_path: Path) -> None:
    """rclpy's CDR as is: the same length and the same message back through rclpy's own
    deserializer. Not byte for byte: the serializer leaves alignment padding (after a
    string, say) unset, so two serializations of one message differ there now and then
    (1 run in 30 failed when this compared bytes: JointState and DiagnosticArray, bytes
    17-19 after the empty frame_id)."""
    from rclpy.serialization import deserialize_message

    path = tmp_path / "run.mcap"
    _write_contract(path)
    with open(path, "rb") as f:
        records = list(make_reader(f).iter_messages(log_time_order=False))
    for _schema, channel, message in records:
        msg = CONTRACT_MESSAGES[channel.topic]
        wire = serialize_message(msg)  # (float32 fields: compare after rclpy's own trip)
        assert len(message.data) == len(wire)
        assert deserialize_message(message.data, type(msg)) == deserialize_message(wire, type(msg))
        assert message.publish_time == message.log_time


def test_file_follows_rosbag2_mcap_conventions(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write_contract(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        header, summary = reader.get_header(), reader.get_summary()
    assert header.profile == "ros2" and "mcap-python" in header.library
    assert summary is not None and summary.statistics.message_count == len(CONTRACT_MESSAGES)
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {"sensor_msgs/msg/Range", "std_msgs/msg/Float64",
                            "sensor_msgs/msg/JointState", "diagnostic_msgs/msg/DiagnosticArray"}
    assert {s.encoding for s in schemas.values()} == {"ros2msg"}
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == set(CONTRACT_MESSAGES)
    for c in channels.values():
        assert c.message_encoding == "cdr"
        assert set(c.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert c.metadata["topic_type_hash"].startswith("RIHS01_")
        assert len(c.metadata["topic_type_hash"]) == len("RIHS01_") + 64
    rng = yaml.safe_load(channels["/range"].metadata["offered_qos_profiles"])
    assert list(rng[0]) == ["history", "depth", "reliability", "durability", "deadline",
                            "lifespan", "liveliness", "liveliness_lease_duration",
                            "avoid_ros_namespace_conventions"]
    assert rng[0]["reliability"] == "best_effort" and rng[0]["history"] == "keep_last"
    assert rng[0]["depth"] == 5 and rng[0]["deadline"] == {"sec": 0, "nsec": 0}
    sp = yaml.safe_load(channels["/altitude_setpoint"].metadata["offered_qos_profiles"])
    assert sp[0]["durability"] == "transient_local" and sp[0]["reliability"] == "reliable"
    assert bag.offered_qos_yaml([]) == "[]"


def test_schema_text_is_the_msg_file_then_each_dependency_once() -> None:
    text = bag.message_definition(Range)
    range_msg = bag._interface_file("sensor_msgs/msg/Range", ".msg").read_text()
    assert text.startswith(range_msg)
    sep = "\n" + "=" * 80 + "\n"
    assert f"{sep}MSG: std_msgs/Header\n" in text
    assert f"{sep}MSG: builtin_interfaces/Time\n" in text
    assert "float32 variance" in text  # Jazzy's Range
    diag = bag.message_definition("diagnostic_msgs/DiagnosticArray")
    headers = [line for line in diag.splitlines() if line.startswith("MSG: ")]
    # rosbag2's order: depth first, dependencies sorted, each type once.
    assert headers == ["MSG: diagnostic_msgs/DiagnosticStatus", "MSG: diagnostic_msgs/KeyValue",
                       "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert bag.message_definition(Float64).strip().endswith("float64 data")


def test_unknown_type_and_unregistered_topic_are_named(tmp_path: Path) -> None:
    with pytest.raises(bag.BagError, match="nosuch_msgs/msg/Thing"):
        bag.message_definition("nosuch_msgs/Thing")
    with pytest.raises(bag.BagError, match="not a ROS message type"):
        bag.type_name("Range")
    with bag.BagWriter(tmp_path / "x.mcap") as b, pytest.raises(bag.BagError, match="/nope"):
        b.write("/nope", b"\0\1\0\0", 0)


def test_existing_file_is_kept_unless_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(bag.BagError, match="exists"):
        bag.BagWriter(path, overwrite=False)
    assert path.read_bytes() == b"precious"


def test_unwritable_path_names_the_path() -> None:
    with pytest.raises(bag.BagError, match=re.escape("/proc/x/y.mcap")):
        bag.BagWriter("/proc/x/y.mcap")


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_chunks_reach_the_disk_once_per_flush_period(tmp_path: Path) -> None:
    """The policy itself, on a fake clock: nothing waits in memory longer than the period."""
    path, clock = tmp_path / "x.mcap", FakeClock()
    b = bag.BagWriter(path, flush_period_s=0.5, clock=clock, serialize=serialize_message)
    on_disk = lambda: [m.message.data for m in bag.read_messages(path)]  # noqa: E731
    for i in range(10):  # t = 0.00 .. 0.45 s: still buffered
        clock.t = 0.05 * i
        b.write_message("/x", Float64(data=float(i)), i)
    assert on_disk() == []
    clock.t = 0.5  # the write that finds the period over flushes itself too
    b.write_message("/x", Float64(data=10.0), 10)
    assert on_disk() == [float(i) for i in range(11)]
    b.write_message("/x", Float64(data=11.0), 11)
    clock.t = 0.9
    assert not b.maybe_flush() and len(on_disk()) == 11
    clock.t = 1.0  # a quiet topic is flushed by the periodic call (the node's timer)
    assert b.maybe_flush() and len(on_disk()) == 12
    with pytest.raises(bag.BagError, match="footer"):
        list(bag.read_messages(path, allow_truncated=False))
    b.close()
    assert len(list(bag.read_messages(path, allow_truncated=False))) == 12


def test_chunk_size_limit_also_closes_chunks(tmp_path: Path) -> None:
    path, clock = tmp_path / "x.mcap", FakeClock()
    b = bag.BagWriter(path, chunk_size=4096, clock=clock, serialize=serialize_message)
    for i in range(200):  # ~ 60 bytes a record: several chunks, clock never moves
        b.write_message("/x", Float64(data=float(i)), i)
    n = len(list(bag.read_messages(path)))
    assert 100 < n < 200
    b.close()


CHILD = textwrap.dedent(
    """
    import sys, time
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64
    from blimp_snn_core.records.bag import BagWriter

    bag = BagWriter(sys.argv[1], serialize=serialize_message)
    for i in range(100_000):
        t = time.time_ns()
        bag.write_message("/x", Float64(data=float(i)), t)
        print(i, t, flush=True)
        time.sleep(0.01)
    """
)


def test_sigkill_loses_at_most_about_one_second(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True,
        env=os.environ.copy(),
    )
    written: list[tuple[int, int]] = []
    try:
        deadline = time.monotonic() + 60.0
        while len(written) < 300 and time.monotonic() < deadline:  # ~3 s of writing
            line = child.stdout.readline()
            if not line:
                break
            i, t = line.split()
            written.append((int(i), int(t)))
        assert len(written) >= 300, "writer did not start"
    finally:
        child.send_signal(signal.SIGKILL)
        rest, _ = child.communicate(timeout=30)
    for line in rest.splitlines():
        i, t = line.split()
        written.append((int(i), int(t)))
    assert child.returncode == -signal.SIGKILL
    got = list(bag.read_messages(path))
    assert got, "nothing recovered"
    assert [m.message.data for m in got] == [float(i) for i in range(len(got))]
    last_written_ns = written[-1][1]
    loss_s = (last_written_ns - got[-1].log_time_ns) / 1e9
    print(f"SIGKILL after {len(written)} messages: recovered {len(got)}, lost {loss_s:.3f} s")
    assert 0.0 <= loss_s <= 1.5
    with pytest.raises(bag.BagError, match="footer"):
        list(bag.read_messages(path, allow_truncated=False))


@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_a_file_cut_anywhere_reads_back_a_prefix(tmp_path: Path, compression: str) -> None:
    """Wherever a crash cuts the file, the reader returns whole chunks and never raises."""
    path, clock = tmp_path / "x.mcap", FakeClock()
    with bag.BagWriter(path, compression=compression, clock=clock,
                       serialize=serialize_message) as b:
        for i in range(40):
            clock.t = 0.1 * i  # a flush every 5 messages
            b.write_message("/x", Float64(data=float(i)), i)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    seen = set()
    data_end = _data_end(path)
    for end in range(8, len(data), 11):
        cut.write_bytes(data[:end])
        values, rep = _read(cut)
        assert values == [float(i) for i in range(len(values))], end
        assert not rep.lost and rep.recovered == len(values), end
        if end >= data_end:  # only the summary or footer is missing
            assert rep.describe() == "summary missing, all 40 messages recovered", end
        else:
            assert rep.describe().startswith("file truncated"), end
        seen.add(len(values))
    assert {0, 6, 36, 40} <= seen  # messages appear chunk by chunk, up to all of them


# ---------------------------------------------------------------------------------------------
# Damaged files: what is recovered and what the report says
# ---------------------------------------------------------------------------------------------


def _two_topic_bag(path: Path, n: int = 60, per_chunk: int = 6) -> Path:
    """``n`` messages alternating /x and /y, one chunk per ``per_chunk`` (log time i/10 s)."""
    clock = FakeClock()
    with bag.BagWriter(path, clock=clock, serialize=serialize_message) as b:
        for i in range(n):
            b.write_message("/x" if i % 2 == 0 else "/y", Float64(data=float(i)), i * 100_000_000)
            if i % per_chunk == per_chunk - 1:
                clock.t += 1.0
                b.maybe_flush()
    return path


def _chunk_indexes(path: Path) -> list:
    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes,
                      key=lambda c: c.chunk_start_offset)  # fmt: skip


def _data_end(path: Path) -> int:
    """Offset just after the DataEnd record: where the summary section starts."""
    from mcap.records import DataEnd
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, DataEnd):
                return f.tell()
    raise AssertionError("no DataEnd")


def _read(path: Path, topics=None) -> tuple[list[float], bag.ReadReport]:
    rep = bag.ReadReport(path)
    return [m.message.data for m in bag.read_messages(path, topics, report=rep)], rep


def test_crc_corrupt_chunk_in_the_middle_is_skipped_and_later_chunks_read(tmp_path: Path) -> None:
    path = _two_topic_bag(tmp_path / "x.mcap")
    chunks = _chunk_indexes(path)
    assert len(chunks) == 10
    bad = chunks[4]  # messages 24..29, log times 2.4..2.9 s
    data = bytearray(path.read_bytes())
    data[bad.chunk_start_offset + bad.chunk_length - 10] ^= 0x5A  # inside its records
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(bytes(data))

    values, rep = _read(corrupt)
    assert values == [float(i) for i in range(60) if not 24 <= i <= 29]
    assert rep.recovered == 54 and rep.total == 60 and rep.lost_messages == 6
    assert rep.has_summary and rep.data_complete and not rep.intact
    [lost] = rep.lost
    assert (lost.start_ns, lost.end_ns, lost.messages, lost.reason) == (
        2_400_000_000, 2_900_000_000, 6, "CRC mismatch")
    text = rep.describe()
    assert "1 corrupt chunk skipped (CRC mismatch)" in text
    assert "t = 2.40-2.90 s" in text and "log time 2.400-2.900 s" in text
    assert "54 of 60 messages recovered, 6 lost (all topics)" in text
    assert "truncated" not in text
    with pytest.raises(bag.BagError, match="is damaged: 1 corrupt chunk"):
        list(bag.read_messages(corrupt, allow_truncated=False))

    # Counts cover every topic, also when only one is asked for.
    x_only, rep = _read(corrupt, ["/x"])
    assert x_only == [float(i) for i in range(0, 60, 2) if not 24 <= i <= 29]
    assert rep.recovered == 54 and rep.lost[0].messages == 6


def test_two_corrupt_chunks_are_each_named(tmp_path: Path) -> None:
    path = _two_topic_bag(tmp_path / "x.mcap")
    chunks = _chunk_indexes(path)
    data = bytearray(path.read_bytes())
    for c in (chunks[1], chunks[7]):
        data[c.chunk_start_offset + c.chunk_length - 10] ^= 0xFF
    path.write_bytes(bytes(data))
    values, rep = _read(path)
    assert len(values) == 48 and [c.start_ns for c in rep.lost] == [600_000_000, 4_200_000_000]
    assert "2 corrupt chunks skipped" in rep.describe()


@pytest.mark.parametrize("where", ["data_end", "in_summary", "footer_half"])
def test_missing_summary_with_every_message_intact_says_so(tmp_path: Path, where: str) -> None:
    path = _two_topic_bag(tmp_path / "x.mcap")
    data = path.read_bytes()
    end = {"data_end": _data_end(path), "in_summary": (_data_end(path) + len(data)) // 2,
           "footer_half": len(data) - 20}[where]  # fmt: skip
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:end])
    values, rep = _read(cut)
    assert values == [float(i) for i in range(60)]
    assert not rep.has_summary and rep.data_complete and not rep.lost
    assert rep.describe() == "summary missing, all 60 messages recovered"
    with pytest.raises(bag.BagError, match="summary missing, all 60"):
        list(bag.read_messages(cut, allow_truncated=False))


@pytest.mark.parametrize("fraction", [0.05, 0.3, 0.6, 0.95])
def test_truncated_file_names_the_time_reached_and_the_count(tmp_path: Path, fraction) -> None:
    path = _two_topic_bag(tmp_path / "x.mcap")
    chunks = _chunk_indexes(path)
    end = round(_data_end(path) * fraction)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:end])
    values, rep = _read(cut)
    whole = sum(c.chunk_start_offset + c.chunk_length <= end for c in chunks)
    assert values == [float(i) for i in range(6 * whole)]  # whole chunks only
    assert not rep.data_complete and not rep.lost and rep.recovered == 6 * whole
    assert rep.describe() == (
        "file truncated (recorder killed, or still being written): last complete chunk at "
        f"t = {max(6 * whole - 1, 0) * 0.1:.1f} s of the recording; {6 * whole} messages "
        "recovered, anything later is lost"
    )


def test_corrupt_chunk_in_a_file_without_summary_is_skipped_too(tmp_path: Path) -> None:
    """Front to back, a chunk whose framing is intact but whose CRC fails is stepped over."""
    path = _two_topic_bag(tmp_path / "x.mcap")
    bad = _chunk_indexes(path)[2]
    data = bytearray(path.read_bytes()[: _data_end(path)])
    data[bad.chunk_start_offset + bad.chunk_length - 10] ^= 0x5A
    path.write_bytes(bytes(data))
    values, rep = _read(path)
    assert values == [float(i) for i in range(60) if not 12 <= i <= 17]
    assert rep.lost[0].messages == 6 and rep.data_complete and not rep.has_summary
    assert "1 corrupt chunk skipped" in rep.describe() and "summary missing" in rep.describe()


def test_replay_reads_past_a_corrupt_chunk_with_the_same_reader(tmp_path: Path) -> None:
    from blimp_snn_core.records.replay import load_recording

    path = _two_topic_bag(tmp_path / "x.mcap")
    bad = _chunk_indexes(path)[4]
    data = bytearray(path.read_bytes())
    data[bad.chunk_start_offset + bad.chunk_length - 10] ^= 0x5A
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(bytes(data))
    rec = load_recording(corrupt)
    assert len(rec.items) == 54  # chunks after the bad one are replayed too
    assert rec.items[-1].log_ns == 5_900_000_000
    assert rec.damage is not None and "1 corrupt chunk skipped" in rec.damage
    assert load_recording(path).damage is None
