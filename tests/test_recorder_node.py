"""The recorder node: contract topics with their QoS, a latched setpoint, clean exits, bad paths."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("mcap_ros2")

import yaml  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState, Range  # noqa: E402
from std_msgs.msg import Float64, String  # noqa: E402

from blimp_snn_core.errors import ConfigError  # noqa: E402
from blimp_snn_core.records import bag  # noqa: E402
from blimp_snn_ros.common import COMMAND_QOS, OK, SENSOR_QOS, SETPOINT_QOS  # noqa: E402
from blimp_snn_ros.nodes.recorder import CONTRACT, DEFAULT_PATH, Recorder  # noqa: E402

DOMAIN_ID = 150 + os.getpid() % 80
RECORDER = Path(sys.executable).with_name("recorder")
PARAMS = Path(__file__).resolve().parents[1] / "params" / "recorder.yaml"


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def spin_until(ex: SingleThreadedExecutor, done, timeout: float = 15.0) -> bool:
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.02)
    return done()


def test_records_contract_topics_with_their_qos_and_the_latched_setpoint(context, tmp_path):
    path = tmp_path / "sub" / "run.mcap"
    talker = rclpy.create_node("talker", context=context)
    pubs = {
        "range": talker.create_publisher(Range, "range", SENSOR_QOS),
        "setpoint": talker.create_publisher(Float64, "altitude_setpoint", SETPOINT_QOS),
        "command": talker.create_publisher(Float64, "motor_command", COMMAND_QOS),
        "actuator": talker.create_publisher(JointState, "actuator_state", COMMAND_QOS),
        "extra": talker.create_publisher(String, "extra", COMMAND_QOS),
    }
    pubs["setpoint"].publish(Float64(data=1.25))  # latched: before the recorder exists
    rec = Recorder(context=context, parameter_overrides=[
        Parameter("path", value=str(path)),
        Parameter("topics", value=[*CONTRACT, "extra"]),  # extra: not in the contract
    ])
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(talker)
    ex.add_node(rec)
    try:
        # "extra" is subscribed by the 1 Hz discovery poll once its publisher is seen.
        assert spin_until(ex, lambda: all(p.get_subscription_count() for p in pubs.values()))
        assert spin_until(ex, lambda: rec.bag.message_counts.get("/altitude_setpoint") == 1)
        for i in range(5):
            r = Range(range=0.5 + i, variance=0.0036)
            r.header.frame_id = "lidar_link"
            pubs["range"].publish(r)
            pubs["command"].publish(Float64(data=-float(i)))
            ex.spin_once(timeout_sec=0.01)
        pubs["actuator"].publish(JointState(name=["servo"], position=[3.0]))
        pubs["extra"].publish(String(data="hello"))
        want = {"/range": 5, "/motor_command": 5, "/actuator_state": 1, "/extra": 1,
                "/altitude_setpoint": 1}
        assert spin_until(
            ex, lambda: all(rec.bag.message_counts.get(t) == n for t, n in want.items())
        ), rec.bag.message_counts
        status = rec._status()
        assert status[0] == OK and status[2]["path"] == path and status[2]["messages"] >= 13
    finally:
        rec.close()
        ex.shutdown()
        rec.destroy_node()
        talker.destroy_node()

    got = list(bag.read_messages(path, allow_truncated=False))
    counts = Counter(m.topic for m in got if m.topic != "/diagnostics")
    assert counts == want
    by_topic = {t: [m.message for m in got if m.topic == t] for t in want}
    assert [m.range for m in by_topic["/range"]] == [0.5, 1.5, 2.5, 3.5, 4.5]
    assert by_topic["/range"][0].header.frame_id == "lidar_link"
    assert [m.data for m in by_topic["/motor_command"]] == [0.0, -1.0, -2.0, -3.0, -4.0]
    assert by_topic["/altitude_setpoint"][0].data == 1.25
    assert list(by_topic["/actuator_state"][0].position) == [3.0]
    assert by_topic["/extra"][0].data == "hello"
    times = [m.log_time_ns for m in got]
    assert times == sorted(times) and abs(times[-1] / 1e9 - time.time()) < 60

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {s.id: s.name for s in summary.schemas.values()}
    channels = {c.topic: c for c in summary.channels.values()}
    assert schemas[channels["/range"].schema_id] == "sensor_msgs/msg/Range"
    assert schemas[channels["/extra"].schema_id] == "std_msgs/msg/String"
    # Offered QoS is the publisher's, as rosbag2 records it (Fast DDS reports no history).
    rng = yaml.safe_load(channels["/range"].metadata["offered_qos_profiles"])
    sp = yaml.safe_load(channels["/altitude_setpoint"].metadata["offered_qos_profiles"])
    assert [q["reliability"] for q in rng] == ["best_effort"]
    assert [(q["reliability"], q["durability"]) for q in sp] == [("reliable", "transient_local")]
    # The publisher's announced type hash is the one rosidl installed next to the .msg.
    assert channels["/range"].metadata["topic_type_hash"] == bag.type_hash(Range)


def test_discover_records_new_topics_stamped_with_sim_time(context, tmp_path):
    """With use_sim_time the log time is the /clock time the message arrived at."""
    path = tmp_path / "sim.mcap"
    talker = rclpy.create_node("talker", context=context)
    clock_pub = talker.create_publisher(Clock, "/clock", 10)
    other = talker.create_publisher(String, "not_in_the_contract", COMMAND_QOS)
    rec = Recorder(context=context, parameter_overrides=[
        Parameter("path", value=str(path)),
        Parameter("topics", value=["motor_command"]),
        Parameter("discover", value=True),
        Parameter("use_sim_time", value=True),
    ])
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(talker)
    ex.add_node(rec)
    sim_now = Clock()
    sim_now.clock.sec = 1234

    def clock_reached() -> bool:
        clock_pub.publish(sim_now)
        return rec.get_clock().now().nanoseconds == 1234 * 10**9

    try:
        assert spin_until(ex, clock_reached)
        assert spin_until(ex, lambda: other.get_subscription_count() > 0)
        other.publish(String(data="found"))
        assert spin_until(ex, lambda: rec.bag.message_counts.get("/not_in_the_contract") == 1)
    finally:
        rec.close()
        ex.shutdown()
        rec.destroy_node()
        talker.destroy_node()
    found = [m for m in bag.read_messages(path) if m.topic == "/not_in_the_contract"]
    assert [(m.message.data, m.log_time_ns) for m in found] == [("found", 1234 * 10**9)]


@pytest.mark.parametrize("clock_comes", [True, False])
def test_messages_before_the_first_clock_are_written_at_its_time(context, tmp_path,
                                                                  clock_comes):
    """On simulated time a message taken before the first /clock (a latched setpoint, for
    a recorder started after the sim) was logged at 0: analyze read a 66 s flight whose
    start was that setpoint and everything else a minute later. Held and written at the
    first clock time; if no clock ever comes, written at 0 on close (nothing is lost)."""
    path = tmp_path / "early.mcap"
    talker = rclpy.create_node("talker", context=context)
    sp = talker.create_publisher(Float64, "altitude_setpoint", SETPOINT_QOS)
    clock_pub = talker.create_publisher(Clock, "/clock", 10)
    sp.publish(Float64(data=0.5))  # (latched: the recorder gets it as it subscribes)
    rec = Recorder(context=context, parameter_overrides=[
        Parameter("path", value=str(path)), Parameter("use_sim_time", value=True)])
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(talker)
    ex.add_node(rec)
    try:
        assert spin_until(ex, lambda: bool(vars(rec).get("_early")))  # held, not written
        assert rec.bag.message_counts.get("/altitude_setpoint", 0) == 0
        if clock_comes:
            now = Clock()
            now.clock.sec = 65

            def clock_reached() -> bool:
                clock_pub.publish(now)
                return rec.get_clock().now().nanoseconds == 65 * 10**9

            assert spin_until(ex, clock_reached)
            sp.publish(Float64(data=1.0))
            assert spin_until(ex, lambda: rec.bag.message_counts.get("/altitude_setpoint") == 2)
    finally:
        rec.close()
        ex.shutdown()
        rec.destroy_node()
        talker.destroy_node()
    got = [(m.message.data, m.log_time_ns) for m in bag.read_messages(path)
           if m.topic == "/altitude_setpoint"]  # fmt: skip
    want = [(0.5, 65 * 10**9), (1.0, 65 * 10**9)] if clock_comes else [(0.5, 0)]
    assert got == want


def test_bad_parameters_are_refused_naming_the_parameter(context, tmp_path):
    with pytest.raises(ConfigError, match="flush_period_s"):
        Recorder(context=context, parameter_overrides=[
            Parameter("path", value=str(tmp_path / "a.mcap")),
            Parameter("flush_period_s", value=100.0),
        ])
    with pytest.raises(ConfigError, match="compression"):
        Recorder(context=context, parameter_overrides=[
            Parameter("path", value=str(tmp_path / "b.mcap")),
            Parameter("compression", value="bzip9"),
        ])
    with pytest.raises(ConfigError, match="topics: 'bad name!'"):
        Recorder(context=context, parameter_overrides=[
            Parameter("path", value=str(tmp_path / "c.mcap")),
            Parameter("topics", value=["range", "bad name!"]),
        ])
    assert list(tmp_path.iterdir()) == []  # refused before any file is made


def test_shipped_params_file_matches_the_defaults(context, tmp_path):
    shipped = yaml.safe_load(PARAMS.read_text())["recorder"]["ros__parameters"]
    rec = Recorder(context=context, parameter_overrides=[
        Parameter("path", value=str(tmp_path / "d.mcap")),
    ])
    try:
        assert shipped.pop("path") == DEFAULT_PATH
        assert {k: rec.get_parameter(k).value for k in shipped} == shipped
    finally:
        rec.close()
        rec.destroy_node()


def _env() -> dict[str, str]:
    env = os.environ.copy()  # the wheels' bootstrap needs LD_LIBRARY_PATH and friends
    env["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def _stopped(proc: subprocess.Popen, sig: int, timeout: float = 30.0) -> str:
    """Send ``sig``, wait for the exit (killed if it does not come); its stderr."""
    try:
        proc.send_signal(sig)
        return proc.communicate(timeout=timeout)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_sigterm_exits_0_and_leaves_a_finalised_file(tmp_path):
    path = tmp_path / "x.mcap"
    proc = subprocess.Popen(
        [str(RECORDER), "--ros-args", "--params-file", str(PARAMS), "-p", f"path:={path}",
         "-p", "flush_period_s:=0.1"],
        stderr=subprocess.PIPE, text=True, env=_env(),
    )
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line or "recording to" in line:
                break
        assert "recording to" in line, "recorder did not start"
        # Its own /diagnostics (1 Hz) is a contract topic: wait until one is on disk.
        while time.monotonic() < deadline and not list(bag.read_messages(path)):
            time.sleep(0.05)
    finally:
        err = _stopped(proc, signal.SIGTERM)
    assert proc.returncode == 0, err
    assert "wrote" in err
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
    assert summary is not None and summary.statistics.message_count >= 1
    assert [c.topic for c in summary.channels.values()] == ["/diagnostics"]
    assert {m.topic for m in bag.read_messages(path, allow_truncated=False)} == {"/diagnostics"}


def test_unwritable_path_exits_2_naming_the_path():
    proc = subprocess.run(
        [str(RECORDER), "--ros-args", "-p", "path:=/proc/x/y.mcap"],
        capture_output=True, text=True, env=_env(), timeout=60,
    )
    assert proc.returncode == 2
    assert re.search(r"error: /proc/x/y\.mcap: cannot create", proc.stderr), proc.stderr


@pytest.mark.parametrize("where, words", [("full", "cannot write (No space left on device)"),
                                          ("under a file", "cannot create its folder")])
def test_a_full_disk_or_a_file_in_the_folder_path_exits_2_in_one_line(tmp_path, where, words):
    """A disk full at start (``/dev/full``) gave two chained tracebacks and exit 1 (the
    error handler's close() flushed again); a file where a folder should be was reported as
    "exists; allow overwrite", and overwrite:=true gave the same."""
    if where == "full" and not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    (tmp_path / "afile").write_text("")
    path = "/dev/full" if where == "full" else str(tmp_path / "afile" / "x.mcap")
    proc = subprocess.run(
        [str(RECORDER), "--ros-args", "-p", f"path:={path}", "-p", "overwrite:=true"],
        capture_output=True, text=True, env=_env(), timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    ours = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
    assert ours == [ln for ln in ours if words in ln] and len(ours) == 1, proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("existing", [False, True])
def test_a_start_refused_for_a_wrongly_typed_parameter_touches_no_file(tmp_path, existing):
    """The recorder checks its arguments before it opens the file: a shadowed wrongly typed
    value (rcl drops it, the check does not) exits 2 naming it, creates no file, and
    with overwrite:=true leaves an earlier recording at the path as it was (opening it
    would have truncated it; before, each refused start left an empty one in runs/)."""
    path = tmp_path / "refused.mcap"
    if existing:
        path.write_bytes(b"an earlier recording")
    bad = tmp_path / "bad.yaml"
    bad.write_text("recorder:\n  ros__parameters:\n    flush_period_s: fast\n")
    proc = subprocess.run(
        [str(RECORDER), "--ros-args", "--params-file", str(bad), "-p", f"path:={path}",
         "-p", "flush_period_s:=0.5", "-p", "overwrite:=true"],
        capture_output=True, text=True, env=_env(), timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert f"{bad}: recorder flush_period_s" in proc.stderr, proc.stderr
    if existing:
        assert path.read_bytes() == b"an earlier recording"
    else:
        assert not path.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["bad.yaml"] + (["refused.mcap"] if existing else [])
    )


def test_discard_deletes_only_its_own_empty_file(tmp_path):
    """BagWriter.discard: a file with no message (a topic registered or not) goes; one
    with messages is closed and kept; a path that now names another file is left alone."""
    empty = bag.BagWriter(tmp_path / "empty.mcap")
    empty.discard()
    assert not (tmp_path / "empty.mcap").exists() and empty.closed
    topic_only = bag.BagWriter(tmp_path / "topic_only.mcap")
    topic_only.add_topic("/x", "std_msgs/msg/Float64")
    topic_only.discard()
    assert not (tmp_path / "topic_only.mcap").exists()
    kept = bag.BagWriter(tmp_path / "kept.mcap")
    kept.add_topic("/x", "std_msgs/msg/Float64")
    kept.write("/x", b"\x00\x01\x00\x00" + bytes(8), 1)
    kept.discard()
    assert [m.topic for m in bag.read_messages(tmp_path / "kept.mcap")] == ["/x"]
    moved = bag.BagWriter(tmp_path / "moved.mcap")
    (tmp_path / "moved.mcap").rename(tmp_path / "elsewhere.mcap")
    (tmp_path / "moved.mcap").write_bytes(b"someone else's")
    moved.discard()
    assert (tmp_path / "moved.mcap").read_bytes() == b"someone else's"


@pytest.mark.parametrize("topics, warned", [("[motor_command]", True),
                                             ("[altitude_setpoint, range, foo]", False)])
def test_a_topics_list_that_leaves_out_what_analyze_needs_is_a_warning(tmp_path, topics,
                                                                       warned):
    """``topics`` replaces the contract's list (docs/ros.md said "plus"): a list without
    altitude_setpoint recorded a file analyze refuses, without a word at the start."""
    proc = subprocess.Popen(
        [str(RECORDER), "--ros-args", "-p", f"path:={tmp_path / 'x.mcap'}",
         "-p", f"topics:={topics}"],
        stderr=subprocess.PIPE, text=True, env=_env(),
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 30
        while not (tmp_path / "x.mcap").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
    finally:
        err = _stopped(proc, signal.SIGINT)
    assert proc.returncode == 0, err
    assert ("topics leaves out /altitude_setpoint, /range" in err) == warned, err
