"""The setpoint node on simulated time: step lists, random schedules, YAML files."""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.parameter import Parameter  # noqa: E402
from ros_harness import Harness  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from blimp_snn_core.errors import ConfigError  # noqa: E402
from blimp_snn_core.schedule import random_schedule  # noqa: E402
from blimp_snn_ros.common import SETPOINT_QOS  # noqa: E402
from blimp_snn_ros.nodes.setpoint import SetpointNode, load_schedule_file  # noqa: E402


def start(**params):
    h = Harness()
    got: list[tuple[float, float]] = []
    node = h.add(SetpointNode, **params)
    h.probe.create_subscription(
        Float64, "altitude_setpoint", lambda m: got.append((h.t, m.data)), SETPOINT_QOS
    )
    h.spin(0.3)  # transient local: the first height arrives even though it was sent earlier
    return h, node, got


def test_step_list_is_published_at_its_times():
    h, _, got = start(levels=[0.5, 1.0, 1.5], hold_s=1.0)
    try:
        h.advance(3.5, step=0.1)
        values = [v for _, v in got]
        assert values == [0.5, 1.0, 1.5]
        t_changes = [t for t, _ in got[1:]]
        assert t_changes == [pytest.approx(1.1, abs=0.05), pytest.approx(2.1, abs=0.05)]
    finally:
        h.close()


def test_random_schedule_is_the_cores_seeded_one():
    h, node, got = start(schedule="random", duration_s=120.0, seed=7)
    try:
        expected = random_schedule(120.0, seed=7, dt=0.1)
        assert list(node.schedule.levels) == list(expected.levels)
        assert got[0][1] == expected.levels[0]
    finally:
        h.close()


def test_yaml_file_schedule(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("steps:\n  - {altitude_m: 0.8, hold_s: 0.5}\n  - {altitude_m: 1.2, hold_s: 5}\n")
    h, _, got = start(schedule="file", file=str(f))
    try:
        h.advance(1.0, step=0.1)
        assert [v for _, v in got] == [0.8, 1.2]
    finally:
        h.close()


@pytest.mark.parametrize(
    "text, where",
    [
        ("steps: [", "not valid YAML"),
        ("levels: [1, 2]\n", "steps: expected a non-empty list"),
        ("steps:\n  - {altitude_m: 1.0, hold_s: -2}\n", r"steps\[0\].hold_s: must be a number"),
        ("steps:\n  - {altitude_m: 1.0}\n", r"steps\[0\]: expected exactly"),
    ],
)
def test_bad_yaml_file_names_the_file_and_field(tmp_path, text, where):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=rf"bad.yaml: {where}"):
        load_schedule_file(f)


def test_bad_file_at_start_and_at_run_time(tmp_path):
    h = Harness()
    try:
        with pytest.raises(ConfigError, match=r"absent\.yaml: cannot read file"):
            h.add(SetpointNode, schedule="file", file=str(tmp_path / "absent.yaml"))
    finally:
        h.close()
    h, node, _ = start(levels=[0.5])
    try:
        res = node.set_parameters_atomically(
            [Parameter("schedule", value="file"), Parameter("file", value="/nope.yaml")]
        )
        assert not res.successful and "/nope.yaml" in res.reason
        assert node.values["schedule"] == "steps"
    finally:
        h.close()


@pytest.mark.parametrize("back_to", [0.0, 3.0])
def test_the_schedule_restarts_when_the_clock_goes_back(back_to):
    """A restarted simulation sets /clock back. The schedule kept its old start and held
    the first height until the new clock passed it (3.2 s of hold at 0.5 m, here, where
    the run asked for 1.0 m after 1 s)."""
    h, node, got = start(levels=[0.5, 1.0, 1.5], hold_s=1.0, repeat=False)
    try:
        h.set_time(10.0)  # the schedule starts at t0 = 10
        h.advance(2.5, step=0.1)
        assert [v for _, v in got] == [0.5, 1.0, 1.5]
        h.t = back_to
        msg_t = round(back_to * 1e9)
        from rosgraph_msgs.msg import Clock

        m = Clock()
        m.clock.sec, m.clock.nanosec = divmod(msg_t, 1_000_000_000)
        h.clock_pub.publish(m)
        h.spin_until(lambda: node.get_clock().now().nanoseconds == msg_t, "the clock set back")
        h.advance(1.5, step=0.1)
        values = [v for _, v in got]
        assert values[3:] == [0.5, 1.0], values  # from the first height again, 1 s apart
        assert not node.finished
    finally:
        h.close()


@pytest.mark.skipif(not __import__("clock_shift").HAVE_GCC, reason="builds a clock shim with gcc")
def test_a_wall_time_schedule_ignores_steps_of_the_system_clock(tmp_path):
    """On wall time the schedule ran on the system clock: stepped 1 h ahead (NTP on a Pi
    without a real-time clock) it skipped to its last height at once; stepped back it held
    (or, restarting on a clock set back, began again). On the steady clock it keeps time."""
    import time

    from clock_shift import ShiftedNode
    from diagnostic_msgs.msg import DiagnosticArray

    with ShiftedNode(tmp_path, "setpoint", "-p", "levels:=[0.5,1.0,1.5]",
                     "-p", "hold_s:=20.0") as run:  # fmt: skip
        got: list[float] = []
        elapsed: list[tuple[float, float]] = []  # (probe's steady s, the node's elapsed_s)

        def diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                for kv in st.values:
                    if kv.key == "elapsed_s":
                        elapsed.append((time.monotonic(), float(kv.value)))

        run.probe.create_subscription(Float64, "altitude_setpoint",
                                      lambda m: got.append(m.data), SETPOINT_QOS)  # fmt: skip
        run.probe.create_subscription(DiagnosticArray, "/diagnostics", diag, 10)
        assert run.spin(30.0, until=lambda: bool(got) and len(elapsed) >= 2), (got, elapsed)
        for step in (3600.0, -3600.0):  # 1 h ahead, then 2 h back
            t0, e0 = elapsed[-1]
            run.shift.step(step)
            n = len(elapsed)
            assert run.spin(10.0, until=lambda n=n: len(elapsed) >= n + 2), elapsed
            t1, e1 = elapsed[-1]
            assert abs((e1 - e0) - (t1 - t0)) < 1.5, (step, elapsed[-4:])  # (kept time)
            assert got == [0.5], got  # (the old schedule jumped to 1.5 at the step ahead)
