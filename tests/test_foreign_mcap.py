"""MCAP files as other writers make them: merged recordings, two types on one topic, topics
written out of order, wall time across a simulation restart or without /clock, namespaces,
split rosbag2 bags, short messages, unknown chunk compression. Each rewrites a synthetic
flight (:func:`flight_files.rewrite`) and checks the figures are the original's, or the
error names the cause."""

from __future__ import annotations

import shutil
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from flight_files import WALL_EPOCH_NS, Rec, pid_flight, rewrite, step_response, write_flight

from blimp_snn_core.records import bag
from blimp_snn_core.records.analyze import analyze_flight
from blimp_snn_core.records.flights import FlightError, load_flight
from blimp_snn_core.records.replay import load_recording

INT32 = ("std_msgs/msg/Int32", "ros2msg", b"int32 data\n")
FLOAT64 = ("std_msgs/msg/Float64", "ros2msg", b"float64 data\n")


def _same(a, b) -> None:
    for field in ("t", "reference", "altitude", "command"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)


def _same_figures(a, b) -> None:
    """The step figures, within a tick: a time mapped through another clock (or read from
    wall-clock nanoseconds in float64) may put a grid point a rounding either side of a
    sample."""
    fa, fb = analyze_flight(a).steps, analyze_flight(b).steps
    assert len(fa) == len(fb) >= 2
    for x, y in zip(fa, fb, strict=True):
        assert y.rise_time_s == pytest.approx(x.rise_time_s, abs=0.11, nan_ok=True)
        assert y.overshoot_m == pytest.approx(x.overshoot_m, abs=0.01, nan_ok=True)


def _by_log(recs: list[Rec]) -> list[Rec]:
    return sorted(recs, key=lambda r: r.log_ns)


def test_every_message_twice_on_two_channels_is_read_once(tmp_path: Path) -> None:
    """Two recordings of one flight merged into one file (a second recorder, 1 ms later):
    every message was read twice, so a dataset doubled and the error signal had two
    samples a tick."""
    src = write_flight(tmp_path / "a.mcap", pid_flight(3, 40.0))
    dup = rewrite(src, tmp_path / "dup.mcap", lambda recs: _by_log(
        recs + [replace(r, log_ns=r.log_ns + 1_000_000, channel=r.channel + "#2") for r in recs]))
    a, b = load_flight(src), load_flight(dup)
    _same(a, b)
    for x, y in zip(a.error_signal()[:2], b.error_signal()[:2], strict=True):
        np.testing.assert_array_equal(x, y)
    assert [n for n in b.notes if "recorded twice" in n and "/range" in n], b.notes
    rec = load_recording(dup)  # replay: each message once too
    assert len(rec.items) == len(load_recording(src).items)
    assert [n for n in rec.notes if "republished once" in n], rec.notes
    assert not [n for n in b.notes if "more often than its period" in n], b.notes


def test_two_publishers_on_two_channels_keep_every_message(tmp_path: Path) -> None:
    """Channels whose messages differ (two publishers, alternately) are all read."""
    src = write_flight(tmp_path / "a.mcap", pid_flight(4, 30.0))

    def alternate(recs: list[Rec]) -> list[Rec]:
        return [replace(r, channel=r.channel + "#2") if r.topic == "/range" and k % 2 else r
                for k, r in enumerate(recs)]  # fmt: skip

    b = load_flight(rewrite(src, tmp_path / "two.mcap", alternate))
    _same(load_flight(src), b)
    assert [n for n in b.notes if n.startswith("/range: on more than one channel")
            and "every message read" in n], b.notes


def test_messages_of_another_type_on_a_contract_topic_are_left_out(tmp_path: Path) -> None:
    """An Int32 setpoint publisher beside ours made the setpoint 7 m (546 cm of hold error,
    no note); a Float64 on /range ended in an AttributeError traceback."""
    src = write_flight(tmp_path / "a.mcap", pid_flight(5, 30.0))

    def add_others(recs: list[Rec]) -> list[Rec]:
        extra = []
        for r in recs:
            if r.topic == "/altitude_setpoint":
                extra.append(Rec(r.topic, INT32, r.log_ns + 1, b"\0\1\0\0" + struct.pack("<i", 7),
                                 "sp#i32"))  # fmt: skip
            if r.topic == "/motor_command":
                extra.append(Rec("/range", FLOAT64, r.log_ns, b"\0\1\0\0" + struct.pack("<d", 9.9),
                                 "range#f64"))  # fmt: skip
        return _by_log(recs + extra)

    mixed = rewrite(src, tmp_path / "mixed.mcap", add_others)
    b = load_flight(mixed)
    _same(load_flight(src), b)
    assert [n for n in b.notes if n.startswith("/altitude_setpoint: ") and "Int32" in n]
    assert [n for n in b.notes if n.startswith("/range: ") and "Float64 messages left out" in n]
    rec = load_recording(mixed)  # replay: one publisher per topic carries only its type
    assert {(i.topic, i.type_name) for i in rec.items if i.topic in ("/range",
            "/altitude_setpoint")} == {("/range", "sensor_msgs/msg/Range"),
                                       ("/altitude_setpoint", "std_msgs/msg/Float64")}  # fmt: skip
    assert [n for n in rec.notes if "Float64 messages not republished" in n]


def test_a_file_of_another_type_only_is_still_refused(tmp_path: Path) -> None:
    src = write_flight(tmp_path / "a.mcap", pid_flight(5, 20.0))
    other = rewrite(src, tmp_path / "i32.mcap", lambda recs: [
        Rec(r.topic, INT32, r.log_ns, b"\0\1\0\0" + struct.pack("<i", 1), r.channel)
        if r.topic == "/altitude_setpoint" else r for r in recs])  # fmt: skip
    with pytest.raises(FlightError, match="altitude_setpoint holds std_msgs/Int32 messages"):
        load_flight(other)


def test_a_topic_written_late_in_the_file_is_not_a_second_flight(tmp_path: Path) -> None:
    """A writer that buffers one topic writes it 1.2 s late in file order: valid MCAP. It
    was taken for a restart, and 1.1 s of a 30 s flight analysed."""
    src = write_flight(tmp_path / "a.mcap", pid_flight(6, 30.0))
    late = rewrite(src, tmp_path / "late.mcap", lambda recs: sorted(
        recs, key=lambda r: r.log_ns + (1_200_000_000 if r.topic == "/motor_command" else 0)))
    b = load_flight(late)
    _same(load_flight(src), b)
    assert not [n for n in b.notes if "goes back" in n], b.notes


def test_a_wall_time_file_across_a_sim_restart_reads_the_first_flight(tmp_path: Path) -> None:
    """``ros2 bag record`` (wall time) left running while the simulation restarted: log
    times keep rising, /clock starts again at 0. The two flights were merged into one."""
    first = step_response(overshoot=0.2, offset=0.03, duration=50.0)
    alone = write_flight(tmp_path / "alone.mcap", first, rosbag2=True)
    both = write_flight(tmp_path / "both.mcap", first, rosbag2=True,
                        then=step_response(overshoot=0.6, offset=0.1, duration=30.0))  # fmt: skip

    def wall(recs: list[Rec]) -> list[Rec]:
        top, shift, out = 0, 0, []
        for r in recs:
            if not shift and r.log_ns < top - 10**9:  # (the restart: from here on, later)
                shift = top - r.log_ns + 10_000_000
            top = max(top, r.log_ns)
            out.append(replace(r, log_ns=r.log_ns + shift))
        return out

    b = load_flight(rewrite(both, tmp_path / "wall.mcap", wall))
    _same(load_flight(alone), b)
    assert [n for n in b.notes if n.startswith("/clock goes back by") and "only the first" in n]


def test_a_wall_time_file_without_clock_is_timed_by_the_header_stamps(tmp_path: Path) -> None:
    """A 10x simulation recorded on wall time without /clock: every time figure read a tenth
    of the truth (a 102 s flight read 10.2 s), noted only as late ticks."""
    src = write_flight(tmp_path / "a.mcap", pid_flight(7, 40.0))
    fast = rewrite(src, tmp_path / "fast.mcap", lambda recs: [
        replace(r, log_ns=WALL_EPOCH_NS + r.log_ns // 10) for r in recs])  # fmt: skip
    a, b = load_flight(src), load_flight(fast)
    assert b.time_base == "sim time from the range header stamps"
    assert [n for n in b.notes if n.startswith("log times advance at 0.1x the range header")]
    assert b.t[-1] == pytest.approx(a.t[-1], abs=0.2) and b.t[-1] > 35.0
    _same_figures(a, b)
    # the same flight on wall time at 1x (stamps and log times agree in rate) is not mapped
    real = load_flight(rewrite(src, tmp_path / "real.mcap", lambda recs: [
        replace(r, log_ns=WALL_EPOCH_NS + r.log_ns) for r in recs]))  # fmt: skip
    assert real.time_base == "log time (receive time)"
    _same_figures(a, real)


def test_the_tick_note_says_early_when_ticks_come_too_often(tmp_path: Path) -> None:
    """Ticks at half the controller's period were noted as "late or skipped"."""
    src = write_flight(tmp_path / "a.mcap", replace(pid_flight(8, 30.0), period_s=0.1))
    ticks = ("/motor_command", "/controller/error")
    twice = rewrite(src, tmp_path / "twice.mcap", lambda recs: _by_log(recs + [
        replace(r, log_ns=r.log_ns + 50_000_000) for r in recs if r.topic in ticks]))
    notes = load_flight(twice).notes
    assert [n for n in notes if "more often than its period" in n], notes
    assert not [n for n in notes if "came late" in n], notes


def test_a_message_shorter_than_its_schema_is_a_clear_error(tmp_path: Path) -> None:
    """mcap-ros2's struct.error on a short message was a traceback (exit 1)."""
    src = write_flight(tmp_path / "a.mcap", pid_flight(9, 20.0))
    def shorten(recs: list[Rec]) -> list[Rec]:
        k = [i for i, r in enumerate(recs) if r.topic == "/range"][50]
        return [*recs[:k], replace(recs[k], data=recs[k].data[:10]), *recs[k + 1:]]

    cut = rewrite(src, tmp_path / "cut.mcap", shorten)
    with pytest.raises(FlightError, match=r"cut\.mcap: a message cannot be decoded \(error:"):
        load_flight(cut)


def test_a_recording_under_a_namespace_names_the_option(tmp_path: Path) -> None:
    src = write_flight(tmp_path / "a.mcap", pid_flight(10, 20.0))
    ns = rewrite(src, tmp_path / "ns.mcap", lambda recs: [
        r if r.topic in ("/clock", "/diagnostics")
        else replace(r, topic="/blimp1" + r.topic, channel="/blimp1" + r.channel)
        for r in recs])  # fmt: skip
    with pytest.raises(FlightError, match="try --namespace blimp1"):
        load_flight(ns)
    _same(load_flight(src), load_flight(ns, namespace="blimp1"))


def test_a_split_rosbag2_bag_is_named_as_such(tmp_path: Path) -> None:
    """Following the folder error's advice on a split bag gave a cut step with no word."""
    src = write_flight(tmp_path / "a.mcap", pid_flight(11, 20.0))
    folder = tmp_path / "bag"
    folder.mkdir()
    for part in ("bag_0.mcap", "bag_1.mcap"):
        shutil.copy(src, folder / part)
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 9\n"
                                          "  relative_file_paths:\n  - bag_0.mcap\n"
                                          "  - bag_1.mcap\n")  # fmt: skip
    with pytest.raises(FlightError, match=r"split into 2 files \(bag_0.mcap, bag_1.mcap\)"):
        load_flight(folder)
    part = load_flight(folder / "bag_0.mcap")
    assert [n for n in part.notes if n.startswith("this file is part 1 of 2 of the rosbag2")]
    assert not [n for n in load_flight(src).notes if "rosbag2 bag" in n]
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information:\n"
                                          "  relative_file_paths: [bag_0.mcap]\n")  # fmt: skip
    with pytest.raises(FlightError, match=r"is a folder; pass the .mcap file inside it \(.*"
                                          r"bag_0.mcap\)"):
        load_flight(folder)


def test_a_chunk_of_unknown_compression_is_named_not_called_corrupt(tmp_path: Path) -> None:
    src = write_flight(tmp_path / "a.mcap", pid_flight(12, 20.0))
    z = rewrite(src, tmp_path / "z.mcap", lambda recs: recs, compression="zstd")
    data = z.read_bytes().replace(b"\x04\x00\x00\x00zstd", b"\x04\x00\x00\x00brot")
    (tmp_path / "brot.mcap").write_bytes(data)
    rep = bag.ReadReport(tmp_path / "brot.mcap")
    assert not list(bag.read_messages(tmp_path / "brot.mcap", report=rep))
    text = rep.describe()
    assert "unknown compression 'brot'" in text and "CRC" not in text, text


def test_lost_chunks_of_a_file_without_indexes_have_an_unknown_count(tmp_path: Path) -> None:
    """Front to back without message indexes, a lost chunk read as '0 messages'."""
    src = write_flight(tmp_path / "a.mcap", pid_flight(13, 60.0))
    plain = rewrite(src, tmp_path / "plain.mcap", lambda recs: recs, compression="none",
                    index=False, chunk_size=32 * 1024)  # fmt: skip
    data = bytearray(plain.read_bytes())
    chunks, at = [], 8  # (records after the magic: opcode, length, content)
    while at + 9 <= len(data):
        n = int.from_bytes(data[at + 1:at + 9], "little")
        if data[at] == 0x06:  # a chunk
            chunks.append(at + 9 + n)
        at += 9 + n
    assert len(chunks) >= 3
    for end in chunks[1:3]:  # (not the first: it holds the channel records)
        data[end - 10] ^= 0x5A  # (inside the chunk's records: its CRC fails)
    plain.write_bytes(bytes(data))
    rep = bag.ReadReport(plain)
    list(bag.read_messages(plain, report=rep))
    assert len(rep.lost) == 2 and all(c.messages is None for c in rep.lost), rep.lost
    assert "0 messages" not in rep.describe()


def test_statuses_of_another_namespaces_controller_are_not_this_flights(tmp_path: Path) -> None:
    """/diagnostics is absolute: two blimps' controllers (pid in /blimp1, pd in /blimp2)
    meet there, and /blimp1's recording read ``pid -> pd -> pid ...``. Statuses now carry
    the node's full name; the flight takes its namespace's."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import serialize_message

    src = write_flight(tmp_path / "a.mcap", replace(pid_flight(14, 20.0), mode=None))

    def status(name: str, mode: str) -> bytes:
        st = DiagnosticStatus(name=name, values=[KeyValue(key="mode", value=mode),
                                                 KeyValue(key="period_s", value="0.1")])
        return serialize_message(DiagnosticArray(status=[st]))

    schema = ("diagnostic_msgs/msg/DiagnosticArray", "ros2msg",
              bag.message_definition("diagnostic_msgs/msg/DiagnosticArray").encode())

    def two_blimps(recs: list[Rec]) -> list[Rec]:
        out = [r if r.topic in ("/clock",) else replace(r, topic="/blimp1" + r.topic,
               channel="/blimp1" + r.channel) for r in recs]  # fmt: skip
        for k in range(20):
            t = k * 1_000_000_000
            out += [Rec("/diagnostics", schema, t, status("blimp1/controller", "pid"), "d"),
                    Rec("/diagnostics", schema, t + 1, status("blimp2/controller", "pd"), "d")]
        return _by_log(out)

    f = load_flight(rewrite(src, tmp_path / "two.mcap", two_blimps), namespace="blimp1")
    assert (f.controller, f.controller_source) == ("pid", "/diagnostics mode"), f.notes
    assert not [n for n in f.notes if "mode changed" in n or "more than one period" in n]
