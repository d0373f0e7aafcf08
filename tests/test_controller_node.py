"""The controller node in-process, on simulated time: commands, refused inputs, mode changes."""

from __future__ import annotations

import math

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from ros_harness import Harness  # noqa: E402
from sensor_msgs.msg import Range  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from test_onboard import write_net  # noqa: E402

from blimp_snn_core.errors import ConfigError, ControllerFileError  # noqa: E402
from blimp_snn_core.pid import PID  # noqa: E402
from blimp_snn_ros.common import COMMAND_QOS, SENSOR_QOS, SETPOINT_QOS, WARN  # noqa: E402
from blimp_snn_ros.nodes.controller import ControllerNode  # noqa: E402


class Rig:
    """The node under test plus probe publishers and recorders of its outputs."""

    def __init__(self, **params) -> None:
        self.h = Harness()
        self.node = self.h.add(ControllerNode, **params)
        p = self.h.probe
        self.range_pub = p.create_publisher(Range, "range", SENSOR_QOS)
        self.sp_pub = p.create_publisher(Float64, "altitude_setpoint", SETPOINT_QOS)
        self.got: dict[str, list[float]] = {}
        for topic in ("motor_command", "controller/error", "controller/p", "controller/i",
                      "controller/d", "controller/snn_pd", "controller/snn_i"):  # fmt: skip
            self.got[topic] = []
            p.create_subscription(
                Float64, topic, lambda m, t=topic: self.got[t].append(m.data), COMMAND_QOS
            )
        self.diags: list = []
        p.create_subscription(DiagnosticArray, "/diagnostics", self._diag, 10)
        self.h.start()

    def _diag(self, msg: DiagnosticArray) -> None:
        self.diags += [s for s in msg.status if s.name.rpartition("/")[2] == "controller"]

    def _send(self, pub, topic: str, msg) -> None:
        """Publish and spin until the node has handled it (no fixed window)."""
        n = self.h.delivered(self.node, topic)
        pub.publish(msg)
        self.h.wait_delivered(self.node, topic, n + 1)

    def range(self, r: float) -> None:
        self._send(self.range_pub, "range", Range(range=r))

    def setpoint(self, x: float) -> None:
        self._send(self.sp_pub, "altitude_setpoint", Float64(data=x))

    def tick(self, r: float | None = None) -> float:
        """Optionally feed a range, advance one 0.1 s tick, return the last command."""
        if r is not None:
            self.range(r)
        n = len(self.got["motor_command"])
        # set_time runs the tick and waits until its reliable messages (command, error,
        # terms) are acknowledged and handled by the probe.
        self.h.set_time(round(self.h.t + 0.1, 6))
        self.h.spin_until(lambda: len(self.got["motor_command"]) > n, "the tick's command")
        return self.got["motor_command"][-1]

    def close(self) -> None:
        self.h.close()


@pytest.fixture
def rig(request):
    r = Rig(**getattr(request, "param", {}))
    yield r
    r.close()


def test_commands_are_the_pid_of_setpoint_minus_range(rig):
    rig.setpoint(1.0)
    ref = PID()
    for r in (0.5, 0.6, 0.75, 0.9):
        u = rig.tick(r)
        assert u == pytest.approx(ref.step(1.0 - r))
    assert rig.got["controller/error"][-1] == pytest.approx(0.1)
    terms = ref.terms
    assert rig.got["controller/p"][-1] == pytest.approx(terms["p"])
    assert rig.got["controller/i"][-1] == pytest.approx(terms["i"])
    assert rig.got["controller/d"][-1] == pytest.approx(terms["d"])


def test_stale_range_gives_zero_command_and_a_warning(rig):
    rig.setpoint(1.0)
    assert rig.tick(0.5) > 0
    for _ in range(3):  # 0.3 s without a reading: older than stale_timeout_s = 0.25
        u = rig.tick()
    assert u == 0.0
    rig.h.advance(1.0, step=0.1)
    stale = [d for d in rig.diags if d.level == WARN and "stale" in d.message]
    assert stale, [d.message for d in rig.diags]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 0.05, 12.5])
def test_invalid_range_gives_zero_command_and_a_warning(rig, bad):
    rig.setpoint(1.0)
    assert rig.tick(0.5) > 0
    assert rig.tick(bad) == 0.0
    assert rig.node.counts["invalid_ranges"] == 1
    assert "invalid range" in rig.node.fault
    rig.h.advance(1.0, step=0.1)
    assert any(d.level == WARN and "invalid range" in d.message for d in rig.diags), [
        (d.level, d.message) for d in rig.diags
    ]
    assert rig.tick(0.5) > 0  # a valid reading flies again


@pytest.mark.parametrize("r, lo, hi", [(10.0, 0.3, 8.0), (0.2, 0.3, 8.0), (11.5, 0.1, 4.0)])
def test_a_reading_outside_its_own_min_and_max_range_gives_zero_command(rig, r, lo, hi):
    """sensor_msgs/Range: a value outside the message's [min_range, max_range] is to be
    discarded. 10 m from a sensor whose reach is 8 m flew full down (-3.3 V)."""
    rig.setpoint(1.0)
    assert rig.tick(0.5) > 0
    rig._send(rig.range_pub, "range", Range(range=r, min_range=lo, max_range=hi))
    assert rig.tick() == 0.0
    assert "within the reading's own min_range/max_range" in rig.node.fault, rig.node.fault
    rig._send(rig.range_pub, "range", Range(range=0.5, min_range=lo, max_range=hi))
    assert rig.tick() > 0 if lo <= 0.5 <= hi else rig.tick() == 0.0
    # limits a publisher left unset (0, 0) or set nonsensically are not taken
    for bad in ((0.0, 0.0), (5.0, 1.0), (math.nan, 8.0)):
        rig._send(rig.range_pub, "range", Range(range=10.0, min_range=bad[0], max_range=bad[1]))
        assert rig.tick() != 0.0


def test_no_setpoint_gives_zero_command(rig):
    assert rig.tick(0.5) == 0.0
    assert rig.node.fault == "no setpoint yet"


def test_bad_setpoint_is_ignored_and_the_previous_one_kept(rig):
    rig.setpoint(1.0)
    rig.setpoint(math.nan)
    rig.setpoint(-3.0)
    assert rig.node.setpoint_m == 1.0 and rig.node.counts["bad_setpoints"] == 2
    assert rig.tick(0.5) > 0


def test_short_dropout_keeps_the_integral_and_long_one_resets_it(rig):
    rig.setpoint(1.0)
    for _ in range(20):
        rig.tick(0.5)
    i_before = rig.got["controller/i"][-1]
    rig.tick(math.nan)  # 0.1 s fault: no reset
    rig.tick(0.5)
    assert rig.got["controller/i"][-1] > i_before
    for _ in range(12):  # 1.2 s fault >= reset_after_s
        rig.tick(math.nan)
    rig.tick(0.5)
    first = PID()
    first.step(0.5)
    assert rig.got["controller/i"][-1] == pytest.approx(first.terms["i"])  # integral restarted
    assert rig.node.counts["resets"] == 1


@pytest.mark.parametrize("jump_s", [3600.0, -50.0])
def test_a_gap_without_ticks_or_a_clock_set_back_resets_the_controller(rig, jump_s):
    """The fault was timed from the first refused tick: an hour with no tick at all (a
    stalled process, the clock jumping ahead) then one stale tick kept the integral, and a
    simulation restarted at an earlier time carried the last flight's state into the
    next (now - fault_since < 0). The gap is now timed between flown ticks."""
    rig.setpoint(1.0)
    rig.h.set_time(100.0)
    for _ in range(20):
        rig.tick(0.5)
    assert rig.got["controller/i"][-1] > 0.05 and rig.node.counts["resets"] == 1
    h = rig.h
    h.t = round(h.t + jump_s, 6)
    from rosgraph_msgs.msg import Clock

    m = Clock()
    m.clock.sec, m.clock.nanosec = divmod(round(h.t * 1e9), 1_000_000_000)
    h.clock_pub.publish(m)
    h.spin_until(lambda: abs(rig.node.get_clock().now().nanoseconds - round(h.t * 1e9)) < 1000,
                 "the clock at the jump")  # fmt: skip
    rig.tick()  # (stale: the last reading is from before the jump)
    rig.tick(0.5)
    first = PID()
    first.step(0.5)
    assert rig.got["controller/i"][-1] == pytest.approx(first.terms["i"])  # integral restarted
    assert rig.node.counts["resets"] == 2


def test_unknown_mode_at_start_names_the_value():
    h = Harness()
    try:
        with pytest.raises(ConfigError, match="'bogus' is not one of"):
            h.add(ControllerNode, mode="bogus")
    finally:
        h.close()


def test_bad_controller_file_at_start_names_the_file(tmp_path):
    bad = tmp_path / "garbage.json"
    bad.write_text("{not json")
    h = Harness()
    try:
        with pytest.raises(ControllerFileError, match=r"garbage\.json"):
            h.add(ControllerNode, mode="snn_pd", pd_file=str(bad))
    finally:
        h.close()


def test_run_time_mode_change_swaps_the_controller_or_is_refused(rig, tmp_path):
    rig.setpoint(1.0)
    rig.tick(0.5)
    res = rig.node.set_parameters([Parameter("mode", value="bogus")])[0]
    assert not res.successful and "'bogus'" in res.reason
    missing = str(tmp_path / "absent.json")
    res = rig.node.set_parameters_atomically(
        [Parameter("mode", value="snn_pd"), Parameter("pd_file", value=missing)]
    )
    assert not res.successful and "absent.json" in res.reason
    assert rig.node.mode == "pid"
    pd = write_net(tmp_path, "pd", "lif")
    i = write_net(tmp_path, "i", "iwta")
    res = rig.node.set_parameters_atomically(
        [Parameter("mode", value="snn_full"), Parameter("pd_file", value=str(pd)),
         Parameter("i_file", value=str(i))]
    )  # fmt: skip
    assert res.successful, res.reason
    assert set(rig.node.controller.terms) == {"snn_pd", "snn_i"}
    n = len(rig.got["controller/snn_pd"])
    rig.tick(0.5)
    rig.h.spin(0.2, until=lambda: len(rig.got["controller/snn_pd"]) > n)
    assert len(rig.got["controller/snn_pd"]) > n


def test_setting_the_values_it_has_keeps_the_controller_and_its_integral(rig, tmp_path):
    """``ros2 param load`` re-sets every parameter: each build parameter set rebuilt the
    controller and reset it, and the integral holding a heavy blimp up was gone. A set that
    changes nothing keeps it; a net file changed on disk under the same name is reloaded."""
    rig.setpoint(1.0)
    for _ in range(20):
        rig.tick(0.5)
    i_before = rig.got["controller/i"][-1]
    same = [Parameter(n, value=getattr(rig.node, n))
            for n in ("mode", "pd_file", "i_file", "gains_file")]  # fmt: skip
    assert all(r.successful for r in rig.node.set_parameters(same))
    rig.tick(0.5)
    assert rig.got["controller/i"][-1] > i_before  # (kept: one more step of it)
    pd = write_net(tmp_path, "pd", "lif")
    res = rig.node.set_parameters([Parameter("pd_file", value=str(pd))])[0]
    assert res.successful and rig.node._pending is None
    old = rig.node.controller
    assert rig.node.set_parameters([Parameter("pd_file", value=str(pd))])[0].successful
    assert rig.node.controller is old  # (the same file, unchanged: kept)
    pd.write_text(pd.read_text() + "\n")  # (new bytes on disk: a retrained net, say)
    assert rig.node.set_parameters([Parameter("pd_file", value=str(pd))])[0].successful
    assert rig.node.controller is not old  # (changed on disk: reloaded)


@pytest.mark.parametrize("change", [{"max_range_m": 1.2}, {"min_range_m": 1.6}])
def test_a_range_window_that_excludes_the_setpoint_is_refused(rig, change):
    """Narrowed under the setpoint (1.5 m, then max_range_m 1.2) the window was taken: the
    controller drove to its edge, where every reading is refused, full thrust then 0 V in
    turn. Refused now, naming the setpoint; a window that holds it is taken."""
    rig.setpoint(1.5)
    rig.tick(1.0)
    (name, value), = change.items()
    res = rig.node.set_parameters([Parameter(name, value=value)])[0]
    assert not res.successful and "the setpoint 1.5 m is outside" in res.reason, res.reason
    assert getattr(rig.node.gate, name) != value
    ok = rig.node.set_parameters([Parameter("max_range_m", value=2.0)])[0]
    assert ok.successful and rig.node.gate.max_range_m == 2.0


@pytest.mark.skipif(not __import__("clock_shift").HAVE_GCC, reason="builds a clock shim with gcc")
@pytest.mark.parametrize("step_s", [3600.0, -3600.0])
def test_a_system_clock_step_neither_refuses_a_tick_nor_resets_the_controller(tmp_path, step_s):
    """On wall time the range's age was on the system clock: a step (NTP) made the reading
    an hour old or from the future, the tick gave 0 V, and the next flown tick reset the
    controller (the integral that holds the blimp up gone). Ages are on the steady clock."""
    from clock_shift import ShiftedNode

    with ShiftedNode(tmp_path, "controller") as run:
        cmds: list[float] = []
        i_term: list[float] = []
        run.probe.create_subscription(Float64, "motor_command", lambda m: cmds.append(m.data),
                                      COMMAND_QOS)  # fmt: skip
        run.probe.create_subscription(Float64, "controller/i", lambda m: i_term.append(m.data),
                                      COMMAND_QOS)  # fmt: skip
        range_pub = run.probe.create_publisher(Range, "range", SENSOR_QOS)
        sp = run.probe.create_publisher(Float64, "altitude_setpoint", SETPOINT_QOS)
        sp.publish(Float64(data=1.5))
        run.probe.create_timer(0.02, lambda: range_pub.publish(
            Range(range=1.0, min_range=0.1, max_range=12.0)))  # fmt: skip
        run.spin(30.0, until=lambda: len(i_term) >= 10)
        assert len(i_term) >= 10, "the controller never flew"
        n_cmd, n_i = len(cmds), len(i_term)
        run.shift.step(step_s)
        run.spin(1.5)
        after = cmds[n_cmd:]
        assert after and 0.0 not in after, after  # (no refused tick: that is 0 V)
        i_after = i_term[n_i:]
        assert i_after and min(i_after) > i_term[n_i - 1], (i_term[n_i - 3:n_i], i_after[:3])


@pytest.mark.parametrize("param", ["pd_file", "i_file", "gains_file"])
def test_a_fifo_or_a_folder_as_a_file_is_refused_without_blocking(rig, tmp_path, param):
    """A FIFO set as a file at run time blocked the node in the read for good: the
    parameter service never answered, the ticks stopped, SIGINT was ignored."""
    import os
    import threading

    rig.setpoint(1.0)
    rig.tick(0.5)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    out: list = []
    t = threading.Thread(target=lambda: out.append(
        rig.node.set_parameters([Parameter(param, value=str(fifo))])[0]), daemon=True)
    t.start()
    t.join(10.0)
    if t.is_alive():
        for _ in range(5):  # (each loader opens it again: let the thread end)
            fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK) if t.is_alive() else -1
            if fd >= 0:
                os.close(fd)
            t.join(1.0)
        pytest.fail(f"setting {param} to a FIFO blocked")
    assert not out[0].successful and "not a regular file (a FIFO)" in out[0].reason, out[0]
    res = rig.node.set_parameters([Parameter(param, value=str(tmp_path))])[0]
    assert not res.successful and "not a regular file (a folder)" in res.reason, res.reason
    assert rig.tick(0.5) != 0.0  # (still flying the old controller)


def test_a_reset_time_shorter_than_a_tick_gap_is_refused(rig):
    """reset_after_s 0 or 0.1 (the descriptor allowed 0-600) reset the controller at every
    0.1 s tick: the integral never built up and the derivative was always 0."""
    for value in (0.0, 0.1, 0.12):
        res = rig.node.set_parameters([Parameter("reset_after_s", value=value)])[0]
        assert not res.successful and "would reset the controller at every tick" in res.reason
    assert rig.node.set_parameters([Parameter("reset_after_s", value=0.13)])[0].successful
    rig.setpoint(1.0)
    for _ in range(10):
        rig.tick(0.5)
    assert rig.node.counts["resets"] == 0 and rig.got["controller/i"][-1] > 0.0
    h = Harness()
    try:
        with pytest.raises(ConfigError, match=r"reset_after_s 0 s is below 1.25 controller"):
            h.add(ControllerNode, reset_after_s=0.0)
    finally:
        h.close()


def test_a_setpoint_publisher_with_incompatible_qos_is_named_in_the_diagnostic(rig):
    """rclpy's default publisher (reliable, volatile) never reaches the controller's
    transient-local subscription: it stayed at "no setpoint yet" and only an rclpy log line
    of the publisher said why. The controller's WARN now names the topic and the policy,
    until a setpoint arrives."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    for qos in (10, QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)):
        rig.h.probe.create_publisher(Float64, "altitude_setpoint", qos)
    rig.h.spin_until(lambda: rig.node.qos_watch.mismatch, "the incompatible-QoS event")
    level, message, _ = rig.node.status()
    assert level == WARN, message
    assert "altitude_setpoint: a publisher offers QoS this node cannot take" in message
    assert "publish reliable, transient local" in message, message
    rig.setpoint(1.0)  # (a matching publisher: the warning goes)
    level, message, _ = rig.node.status()
    assert "cannot take" not in message, message
