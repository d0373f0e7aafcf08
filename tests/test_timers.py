"""Ticks on simulated time run once per period on both executors (blimp_snn_ros/timers.py).

The clock is set in-process (``set_ros_time_override``, what the TimeSource does on each
/clock message), so the sequence of clock jumps the executor sees is exact: a tick's time
and then updates a microsecond later, as a lockstep hold re-sends it.
"""

from __future__ import annotations

import itertools
import time

import pytest
import rclpy
from clock_shift import HAVE_GCC, ShiftedNode
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.time import Time

from blimp_snn_ros.timers import Ticker

PERIOD_NS = 100_000_000
EXECUTORS = {"events": EventsExecutor, "single": SingleThreadedExecutor}
SIM_TIME = [Parameter("use_sim_time", value=True)]


class _Loop:
    """A context, a sim-time node with a 10 Hz tick (a Ticker or a plain rcl timer) that
    records the clock at each call, and an executor."""

    def __init__(self, executor: str, ticker: bool = True, callback=None) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("timed", context=self.ctx, parameter_overrides=SIM_TIME)
        self.clock = self.node.get_clock()
        self.calls: list[int] = []
        cb = callback or (lambda: self.calls.append(self.clock.now().nanoseconds))
        self.tick = (Ticker(self.node, PERIOD_NS / 1e9, cb) if ticker
                     else self.node.create_timer(PERIOD_NS / 1e9, cb))  # fmt: skip
        self.ex = EXECUTORS[executor](context=self.ctx)
        self.ex.add_node(self.node)
        self.spin()

    def spin(self, n: int = 6) -> None:
        for _ in range(n):
            self.ex.spin_once(timeout_sec=0.005)

    def feed(self, times_ns: list[list[int]]) -> list[int]:
        """Tick by tick, set the clock to each update of the list, then spin."""
        for updates in times_ns:
            for t in updates:
                self.clock.set_ros_time_override(
                    Time(nanoseconds=t, clock_type=self.clock.clock_type))
            self.spin()
        return self.calls

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture
def loops():
    made: list[_Loop] = []

    def make(*args, **kw) -> _Loop:
        made.append(_Loop(*args, **kw))
        return made[-1]

    yield make
    for lp in made:
        lp.close()


def _held(ticks: int, resends: int) -> list[list[int]]:
    """Each tick's time, then ``resends`` updates 1 us apart (a lockstep hold)."""
    return [[k * PERIOD_NS + 1000 * r for r in range(resends + 1)] for k in range(1, ticks + 1)]


def test_the_events_executor_repeats_a_plain_sim_time_timer(loops):
    """The upstream behaviour the Ticker exists for (pinned rclpy 7.1.x). If this fails,
    rclpy no longer repeats timer calls, and sim-time ticks could be rcl timers again."""
    calls = loops("events", ticker=False).feed(_held(10, 1))
    ticks = [c // PERIOD_NS for c in calls]
    assert len(set(ticks)) < len(ticks), calls  # some tick ran twice ...
    assert len(set(ticks)) < 10, calls  # ... and some other never ran


@pytest.mark.parametrize("executor", sorted(EXECUTORS))
@pytest.mark.parametrize("resends", [0, 1, 3])
def test_a_sim_time_ticker_runs_once_per_tick_at_the_tick(loops, executor, resends):
    calls = loops(executor).feed(_held(20, resends))
    assert [c // PERIOD_NS for c in calls] == list(range(1, 21)), calls
    # run while the tick's clock (or a re-send of it) stands, not a period late:
    assert all(c % PERIOD_NS <= 1000 * resends for c in calls), calls


@pytest.mark.parametrize("executor", sorted(EXECUTORS))
def test_a_sim_time_ticker_skips_periods_jumped_over_as_an_rcl_timer_does(loops, executor):
    feed = [[1 * PERIOD_NS], [2 * PERIOD_NS + 1000], [5 * PERIOD_NS + 500],
            [6 * PERIOD_NS + 500], [7 * PERIOD_NS + 499, 7 * PERIOD_NS + 1500]]  # fmt: skip
    plain = loops("single", ticker=False).feed(feed)
    ticked = loops(executor).feed(feed)
    assert [c // PERIOD_NS for c in ticked] == [c // PERIOD_NS for c in plain] == [1, 2, 5, 6, 7]


@pytest.mark.parametrize("executor", sorted(EXECUTORS))
def test_a_sim_time_ticker_starts_again_when_the_clock_is_set_back(loops, executor):
    """A restarted simulation: its ticks come again, once each, one period after the
    clock went back."""
    lp = loops(executor)
    lp.feed([[k * PERIOD_NS] for k in range(1, 8)])
    assert len(lp.calls) == 7
    lp.feed([[PERIOD_NS // 2]] + [[PERIOD_NS // 2 + k * PERIOD_NS] for k in range(1, 6)])
    again = lp.calls[7:]
    assert [c - PERIOD_NS // 2 for c in again] == [k * PERIOD_NS for k in range(1, 6)], again


def test_a_sim_time_ticker_does_not_tick_before_its_first_period(loops):
    lp = loops("events")
    lp.feed([[PERIOD_NS - 1001], [PERIOD_NS - 1]])
    assert lp.calls == []
    lp.feed([[PERIOD_NS]])
    assert lp.calls == [PERIOD_NS]


@pytest.mark.parametrize("executor", sorted(EXECUTORS))
def test_a_cancelled_ticker_ticks_no_more(loops, executor):
    lp = loops(executor)
    lp.feed(_held(3, 0))
    lp.tick.cancel()
    lp.feed([[k * PERIOD_NS] for k in range(4, 8)])
    assert [c // PERIOD_NS for c in lp.calls] == [1, 2, 3]
    lp.tick.cancel()  # (twice: nothing)


@pytest.mark.parametrize("executor", sorted(EXECUTORS))
def test_an_exception_in_a_tick_reaches_spin(loops, executor):
    """As a timer callback's does: a node's run loop then reports and exits."""

    def boom() -> None:
        raise RuntimeError("tick failed")

    lp = loops(executor, callback=boom)
    lp.clock.set_ros_time_override(Time(nanoseconds=PERIOD_NS, clock_type=lp.clock.clock_type))
    with pytest.raises(RuntimeError, match="tick failed"):
        for _ in range(50):
            lp.ex.spin_once(timeout_sec=0.005)


def test_a_wall_time_ticker_is_a_timer():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("walled", context=ctx)
        calls: list[float] = []
        tick = Ticker(node, 0.02, lambda: calls.append(time.monotonic()))
        assert not tick.sim and tick.timer is not None
        ex = EventsExecutor(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        assert len(calls) >= 10
        assert min(b - a for a, b in itertools.pairwise(calls)) > 0.005  # one call a period
        tick.cancel()
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_a_ticker_refuses_a_period_of_zero():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("zero", context=ctx, parameter_overrides=SIM_TIME)
        with pytest.raises(ValueError, match="period > 0"):
            Ticker(node, 0.0, lambda: None)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


@pytest.mark.parametrize("executor", sorted(EXECUTORS))
def test_a_ticker_cancelled_with_its_wake_pending_does_not_tick(loops, executor):
    lp = loops(executor)
    lp.clock.set_ros_time_override(Time(nanoseconds=PERIOD_NS, clock_type=lp.clock.clock_type))
    lp.tick.cancel()  # (the jump has started the wake; the executor has not run it)
    lp.spin(20)
    assert lp.calls == []


def test_a_ticker_whose_node_was_destroyed_lets_the_clock_be_set(loops):
    """The clock (kept by whoever holds it) outlives the node: setting it neither raises
    nor ticks."""
    lp = loops("events")
    lp.feed(_held(2, 0))
    lp.ex.remove_node(lp.node)
    lp.node.destroy_node()
    for k in range(3, 6):
        lp.clock.set_ros_time_override(Time(nanoseconds=k * PERIOD_NS,
                                            clock_type=lp.clock.clock_type))  # fmt: skip
    assert [c // PERIOD_NS for c in lp.calls] == [1, 2]


def test_a_collected_ticker_leaves_a_clock_that_can_still_be_set(tmp_path):
    """Node and ticker garbage-collected, the clock kept: rclpy holds jump callbacks by a
    borrowed pointer, so a registration that died with its ticker would crash the process
    (a segfault: hence a child process)."""
    script = tmp_path / "collected.py"
    script.write_text(
        "import gc\n"
        "import rclpy\n"
        "from rclpy.parameter import Parameter\n"
        "from rclpy.time import Time\n"
        "from blimp_snn_ros.timers import Ticker\n"
        "ctx = rclpy.Context(); rclpy.init(context=ctx)\n"
        "node = rclpy.create_node('g', context=ctx,\n"
        "                         parameter_overrides=[Parameter('use_sim_time', value=True)])\n"
        "Ticker(node, 0.1, lambda: None)\n"
        "clock = node.get_clock()\n"
        "node.destroy_node(); del node; gc.collect()\n"
        "for k in range(1, 4):\n"
        "    clock.set_ros_time_override(Time(nanoseconds=k * 10**8,\n"
        "                                     clock_type=clock.clock_type))\n"
        "print('set', flush=True)\n"
        "rclpy.shutdown(context=ctx)\n"
    )
    import subprocess
    import sys

    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert r.returncode == 0 and "set" in r.stdout, (r.returncode, r.stdout, r.stderr)


@pytest.mark.parametrize("executor", sorted(EXECUTORS))
def test_a_ticker_follows_use_sim_time_switched_off_and_on(loops, executor):
    """Off: ticks at the wall rate (a plain timer); on again: ticks on the clock's jumps,
    a period after the switch."""
    lp = loops(executor)
    lp.feed(_held(2, 0))
    lp.node.set_parameters([Parameter("use_sim_time", value=False)])
    n0 = len(lp.calls)
    end = time.monotonic() + 0.65
    while time.monotonic() < end:
        lp.ex.spin_once(timeout_sec=0.01)
    on_wall = len(lp.calls) - n0
    assert 4 <= on_wall <= 8, lp.calls  # 10 Hz of wall time for 0.65 s
    lp.node.set_parameters([Parameter("use_sim_time", value=True)])
    lp.spin()
    n1 = len(lp.calls)
    base = lp.clock.now().nanoseconds
    lp.feed([[base + k * PERIOD_NS] for k in range(1, 5)])
    assert [c - base for c in lp.calls[n1:]] == [k * PERIOD_NS for k in range(1, 5)], lp.calls


@pytest.mark.skipif(not HAVE_GCC, reason="builds a clock shim with gcc")
def test_the_motor_watchdog_zeroes_thrust_when_the_system_clock_steps_back(tmp_path):
    """On wall time the ticks ran on ROS time, the system clock, and rcl fires no jump for
    a step of it: set back 30 s (NTP on a Pi without a real-time clock), the motor's output
    tick, whose watchdog zeroes thrust, waited 30 s with the last command applied. On the
    steady clock the ticks go on, and with no command coming the watchdog zeroes thrust
    within its 0.5 s. The motor runs under tests/clockshift.c (LD_PRELOAD), which steps
    its system clock while its timed waits keep their real length."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from blimp_snn_ros.common import ACTUATOR_TOPIC, COMMAND_QOS, COMMAND_TOPIC

    with ShiftedNode(tmp_path, "motor", "-p", "backend:=sim",
                     "-p", "servo_reversal_time_s:=0.0") as run:  # fmt: skip
        efforts: list[tuple[float, float]] = []
        run.probe.create_subscription(JointState, ACTUATOR_TOPIC,
                                      lambda m: efforts.append((time.monotonic(), m.effort[1])),
                                      COMMAND_QOS)  # fmt: skip
        pub = run.probe.create_publisher(Float64, COMMAND_TOPIC, COMMAND_QOS)
        thrust = lambda: bool(efforts) and efforts[-1][1] == pytest.approx(2.0)  # noqa: E731
        end = time.monotonic() + 30.0
        while time.monotonic() < end and not thrust():
            pub.publish(Float64(data=2.0))
            run.spin(0.1, until=thrust)
        assert thrust(), "the motor never applied the command"
        run.shift.step(-30.0)  # the system clock steps back 30 s
        t_step = time.monotonic()
        zeroed = lambda: bool(efforts) and efforts[-1][0] > t_step and efforts[-1][1] == 0.0  # noqa: E731
        assert run.spin(5.0, until=zeroed), f"thrust held after the clock step: {efforts[-3:]}"
        assert efforts[-1][0] - t_step < 3.0
