"""Shared node plumbing: parameter descriptors with ranges, diagnostics at a rate."""

from __future__ import annotations

import os
import re
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from blimp_snn_ros.common import EXECUTOR_ENV, EXECUTORS, OK, Diagnostics, declare  # noqa: E402


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=100 + os.getpid() % 100)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def test_declared_range_is_enforced(context):
    node = rclpy.create_node("declare_test", context=context)
    try:
        assert declare(node, "rate_hz", 10.0, "Loop rate.", low=1.0, high=50.0) == 10.0
        d = node.describe_parameter("rate_hz")
        assert d.description == "Loop rate."
        assert d.floating_point_range[0].to_value == 50.0
        ok = node.set_parameters([rclpy.parameter.Parameter("rate_hz", value=20.0)])[0]
        bad = node.set_parameters([rclpy.parameter.Parameter("rate_hz", value=99.0)])[0]
        assert ok.successful and not bad.successful
        declare(node, "port", "/dev/ttyS0", "Serial port.", read_only=True)
        ro = node.set_parameters([rclpy.parameter.Parameter("port", value="/dev/x")])[0]
        assert not ro.successful
    finally:
        node.destroy_node()


def test_diagnostics_publish_status_and_values(context):
    node = rclpy.create_node("diag_test", context=context)
    got = []
    node.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
    Diagnostics(node, lambda: (OK, "fine", {"frames_per_s": 100}), rate_hz=20.0)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    deadline = time.monotonic() + 5.0
    while len(got) < 3 and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    node.destroy_node()
    assert len(got) >= 3
    st = got[-1].status[0]
    assert st.name == "diag_test" and st.message == "fine" and st.level == OK
    assert [(kv.key, kv.value) for kv in st.values] == [("frames_per_s", "100")]


def _first_statuses(context, node, publish_now: bool, timeout: float) -> list:
    """The /diagnostics arrays ``node`` publishes from a timer-less Diagnostics (published
    once now if ``publish_now``), spinning until the first arrives or ``timeout`` passes."""
    got: list = []
    node.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
    diag = Diagnostics(node, lambda: (OK, "fine", {}), timer=False)
    if publish_now:
        diag.publish()
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    deadline = time.monotonic() + timeout
    while not got and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    node.destroy_node()
    return got


def test_a_namespaced_nodes_status_names_its_namespace(context):
    """/diagnostics is absolute: two blimps' controllers were both "controller" with no
    hardware id, and a recording of one read the other's mode changes as its own."""
    node = rclpy.create_node("controller", namespace="/blimp1", context=context)
    got = _first_statuses(context, node, True, 5.0)
    assert got and got[0].status[0].name == "blimp1/controller"


def test_diagnostics_without_a_timer_publish_once_per_period_of_the_node_clock(context):
    """timer=False (controller, motor, setpoint): the node's periodic callback calls
    maybe_publish, so the node has one sim-time tick and no second timer of its own. (Two
    timers due on one /clock were first blamed for lost lockstep ticks; the cause found
    later, rclpy's EventsExecutor repeating ROS-time timers (docs/ros.md "Ticks on
    simulated time"), probably explains those too; blimp_snn_ros.timers.Ticker avoids it.)"""
    from rclpy.parameter import Parameter
    from rclpy.time import Time

    node = rclpy.create_node("diag_tick_test", context=context,
                             parameter_overrides=[Parameter("use_sim_time", value=True)])
    sent = []
    diag = Diagnostics(node, lambda: (OK, "fine", {}), rate_hz=1.0, timer=False)
    diag.publish = lambda: sent.append(node.get_clock().now().nanoseconds)
    from rclpy.clock import ClockType

    # no timer on the node clock (its only timer: the steady check for a standing /clock)
    assert diag.timer is None
    assert all(t.clock.clock_type == ClockType.STEADY_TIME for t in node.timers)
    diag._stand_check.cancel()  # (this test counts the sim-time publishes alone)
    clock = node.get_clock()

    def at(t_s: float) -> None:
        clock.set_ros_time_override(Time(nanoseconds=round(t_s * 1e9)))
        diag.maybe_publish()

    try:
        clock._set_ros_time_is_active(True)
        for k in range(31):  # 10 Hz ticks over 3 s: at 0, 1, 2 and 3 s
            at(10.0 + 0.1 * k)
        assert [round(t / 1e9, 3) for t in sent] == [10.0, 11.0, 12.0, 13.0]
        at(0.5)  # the clock went back (a simulation restarted): publish at once
        assert len(sent) == 5
    finally:
        node.destroy_node()


@pytest.mark.parametrize("kind", EXECUTORS)
def test_run_shuts_the_executor_down_before_it_destroys_the_node(kind, monkeypatch):
    """The teardown order that keeps the node's entity destruction out of the executor's
    shutdown (``run``'s docstring: the setpoint's rare hang at exit), with either
    executor: close, remove and shut the executor down, then destroy the node; exit 0
    after the signal (here raised by the node's own timer)."""
    import signal

    from std_msgs.msg import Float64

    from blimp_snn_ros import common

    events: list[str] = []
    real_make = common.make_executor

    class Recording:
        def __init__(self, ex) -> None:
            self.ex = ex

        def add_node(self, node) -> None:
            self.ex.add_node(node)

        def spin_once(self, timeout_sec: float) -> None:
            self.ex.spin_once(timeout_sec=timeout_sec)

        def remove_node(self, node) -> None:
            events.append("remove")
            self.ex.remove_node(node)

        def shutdown(self, timeout_sec: float) -> bool:
            events.append("shutdown")
            return self.ex.shutdown(timeout_sec=timeout_sec)

    def make_node(context):
        node = rclpy.create_node("teardown_order", context=context)
        node.create_subscription(Float64, "teardown_in", lambda m: None, 10)
        node.create_publisher(Float64, "teardown_out", 10)
        node.create_timer(0.05, lambda: signal.raise_signal(signal.SIGINT))
        node.close = lambda: events.append("close")
        destroy = node.destroy_node
        node.destroy_node = lambda: (events.append("destroy"), destroy())
        return node

    monkeypatch.setenv(EXECUTOR_ENV, kind)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
    monkeypatch.setattr(common, "make_executor", lambda c, k=None: Recording(real_make(c, k)))
    assert common.run(make_node, args=[]) == 0
    assert events == ["close", "remove", "shutdown", "destroy"]


def test_a_node_waiting_for_clock_says_so_on_the_steady_clock(context):
    """On simulated time with no /clock (the controller started without the sim), a node
    whose status rides on its sim-time tick published no /diagnostics at all."""
    from rclpy.parameter import Parameter

    from blimp_snn_ros.common import WARN

    node = rclpy.create_node("waiting", context=context,
                             parameter_overrides=[Parameter("use_sim_time", value=True)])
    got = _first_statuses(context, node, False, 12.0)  # (nothing calls maybe_publish)
    assert got, "no status while /clock stood"
    st = got[0].status[0]
    assert st.level == WARN, st.message
    assert re.match(r"simulated time has stood at 0\.0 s for [56] s \(no /clock", st.message)
    assert st.message.endswith("; fine")


def test_slowly_moving_simulated_time_is_no_standing_clock(context):
    """The first check measured the wall time between publishes: at --speed 0.4 (one
    status a simulated second, 2.5 s of wall time) every status read "no /clock". Time
    that moves, however slowly, is no warning; time that stands is."""
    from builtin_interfaces.msg import Time as TimeMsg
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock as ClockMsg

    node = rclpy.create_node("slow", context=context,
                             parameter_overrides=[Parameter("use_sim_time", value=True)])
    clock_pub = node.create_publisher(ClockMsg, "/clock", 10)
    got = []
    node.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
    Diagnostics(node, lambda: (OK, "fine", {}), timer=False)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    t, end = 1.0, time.monotonic() + 7.0
    while time.monotonic() < end:  # 0.05 simulated s every 0.5 wall s: 0.1x
        clock_pub.publish(ClockMsg(clock=TimeMsg(sec=int(t), nanosec=int(t % 1 * 1e9))))
        t += 0.05
        t_next = time.monotonic() + 0.5
        while time.monotonic() < t_next:
            ex.spin_once(timeout_sec=0.05)
    moving = [s.message for a in got for s in a.status]
    end = time.monotonic() + 8.0  # now the clock stands (no more /clock)
    while not got[len(moving):] and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.1)
    node.destroy_node()
    assert not [m for m in moving if "stood" in m], moving
    assert any("has stood at" in s.message for a in got for s in a.status), got
