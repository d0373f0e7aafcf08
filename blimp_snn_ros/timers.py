"""Periodic callbacks on the node clock that run once per period on simulated time too.

Why not ``node.create_timer`` on simulated time: rclpy's EventsExecutor
(``rclpy.experimental``, Jazzy 7.1.x) can call a ROS-time timer again before it is due.
Its timers manager re-checks every timer on each clock jump and queues a dispatch for each
one that is due; when two /clock updates are taken before the first dispatch runs, the
timer is queued twice, and the second call both runs the callback again at the same
simulated time and makes ``rcl_timer_call`` move the timer's next call a whole period
further, so the timer then misses its next tick. Measured (2026-12-17, this module's
tests feed exactly that sequence): a 10 Hz sim-time timer whose every tick came with one
more /clock update 1 us later (what a lockstep hold re-sends) ran every odd tick twice and
never ran the even ones; the SingleThreadedExecutor ran each once. In lockstep, under
load, a lost control tick stalled the simulator for its 1 s timeout (docs/ros.md, "Ticks
on simulated time", has the paced figures). A first fix that dropped the early calls and
reset the timer back onto its schedule fed the executor more of the events that repeat a
dispatch: at 10x the motor's timer was then called early ~470,000 times.

So on simulated time a :class:`Ticker` does not use a ROS-time timer: a jump callback on
the node clock (called as each /clock update sets the time, as rclpy's own
``Clock.sleep_until`` waits) resets a one-shot 1 us steady-clock wake when the time has
reached the next tick, and the wake's callback, an ordinary executor callback (its
exceptions reach ``spin`` as a timer's do), runs the tick if it is still due. The wake is
a timer because the EventsExecutor takes no guard conditions. Its own dispatch can be
repeated too (several resets before it runs), but it cancels itself before anything else,
so a repeat finds it cancelled (``rcl_timer_call`` refuses a cancelled timer), and the tick
is run only while due: once per tick either way.

Ticks fall on the grid of the start time (or of the last time the clock was set back or
ROS time switched on) plus whole periods; a jump over several periods runs one tick and
skips the rest, as rcl's timers do. On wall time (``use_sim_time`` false, or switched off
later) the Ticker runs a plain timer, which that bug does not touch; switched on again, it
goes back to the clock's jumps.

That plain timer runs on the steady clock, not on ROS time (the system clock there). Why:
rcl fires no jump callback for a step of the system clock, so a ROS-time timer just waits
for its old next call to come round: when the clock was set back 20 s (NTP, a Pi without a
real-time clock), the controller's 10 Hz tick and the motor's output tick, whose watchdog
zeroes thrust, both stopped for 20 s and the last command stayed on the motor (measured
with a clock-shifting shim, 2026-12-17). On the steady clock they keep their period
whatever the system clock does, and the ages they compare (range, command) are on the
steady clock too (``common.elapsed_s``), so a step neither stops a tick nor makes a reading
look stale (tests/test_timers.py, test_controller_node.py).
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import Any

from rclpy.clock import Clock, ClockChange, ClockType, JumpHandle, JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node

WAKE_S = 1e-6
"""Period of the one-shot wake timer: as soon as the executor gets to it."""
TICKERS_ATTR = "_blimp_snn_tickers"
"""The node attribute listing its tickers (:func:`cancel_all`)."""
_SWITCH = (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED)
_steady: Clock | None = None


def _steady_clock() -> Clock:
    """One steady clock for every wake (the EventsExecutor runs a manager per clock)."""
    global _steady
    if _steady is None:
        _steady = Clock(clock_type=ClockType.STEADY_TIME)
    return _steady


class Ticker:
    """``callback`` every ``period_s`` of the node clock (see the module docstring).

    :meth:`cancel` ends it; a node should cancel its tickers before it is destroyed (the
    jump callback lives on the clock, which may outlive the node). One left registered
    idles once its node is gone, and goes with the clock.
    """

    def __init__(self, node: Node, period_s: float, callback: Callable[[], Any]) -> None:
        self.node, self.callback = node, callback
        self.period_ns = round(period_s * 1e9)
        if self.period_ns <= 0:
            raise ValueError(f"a ticker needs a period > 0 s, got {period_s!r}")
        self._clock = node.get_clock()
        self.timer = None
        """The plain timer while on wall time; None on simulated time."""
        now = self._clock.now().nanoseconds
        self._last_ns, self._next_ns = now, now + self.period_ns
        self._wake = node.create_timer(WAKE_S, self._on_wake, clock=_steady_clock(),
                                       autostart=False)  # fmt: skip
        self._jump: JumpHandle | None = self._clock.create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1),
                          min_backward=Duration(nanoseconds=-1), on_clock_change=True),
            post_callback=_JumpRelay(self),
        )  # fmt: skip
        # rclpy keeps only a borrowed pointer to the handle: it must live as long as the
        # registration, which may outlast this object (a node dropped without cancel).
        _held_handles(self._clock).add(self._jump)
        if not self.sim:
            self.timer = node.create_timer(period_s, callback, clock=_steady_clock())
        vars(node).setdefault(TICKERS_ATTR, []).append(self)

    @property
    def sim(self) -> bool:
        """Ticking on simulated time (the clock's ROS time override is on)."""
        return bool(getattr(self._clock, "ros_time_is_active", False))

    def _on_jump(self, jump: TimeJump) -> None:
        """Called where the clock was set: only start the wake, never run user code here
        (its error would surface in whoever set the clock, the TimeSource's callback)."""
        wake = self._wake
        if wake is None:
            return
        if (jump.clock_change in _SWITCH or jump.delta.nanoseconds < 0
                or self._clock.now().nanoseconds >= self._next_ns):  # fmt: skip
            wake.reset()

    def _on_wake(self) -> None:
        if self._wake is None:
            return
        self._wake.cancel()  # (first: a repeated dispatch of this wake then finds it off)
        now = self._clock.now().nanoseconds
        if not self.sim:  # on wall time: the plain timer ticks
            if self.timer is None:
                self.timer = self.node.create_timer(self.period_ns / 1e9, self.callback,
                                                    clock=_steady_clock())  # fmt: skip
            return
        if self.timer is not None:  # back on simulated time: a new grid from now
            self.node.destroy_timer(self.timer)
            self.timer = None
            self._last_ns, self._next_ns = now, now + self.period_ns
            return
        if now < self._last_ns:  # set back: a new grid, one period on
            self._next_ns = now + self.period_ns
        self._last_ns = now
        if now < self._next_ns:
            return  # (a wake for a tick already run: several jumps before this callback)
        behind = (now - self._next_ns) // self.period_ns  # periods jumped over: skipped
        self._next_ns += (behind + 1) * self.period_ns
        self.callback()

    def cancel(self) -> None:
        """No further ticks (again: nothing)."""
        if self._jump is not None:
            jump, self._jump = self._jump, None
            _release(self._clock, jump)
        wake, self._wake = self._wake, None
        timer, self.timer = self.timer, None
        for t in (wake, timer):  # (cancelled, not destroyed: the node destroys its timers)
            if t is not None:
                try:
                    t.cancel()
                except InvalidHandle:  # (the node is gone already)
                    pass


def cancel_all(node: Node) -> None:
    """Cancel every :class:`Ticker` made on ``node`` (before it is destroyed)."""
    for t in vars(node).get(TICKERS_ATTR, ()):
        t.cancel()


class _JumpRelay:
    """The jump callback: forwards to its Ticker while the Ticker and its node live, and
    idles once they are gone (it cannot unregister itself: rcl is walking its list of
    callbacks while it runs). :meth:`Ticker.cancel` unregisters it."""

    def __init__(self, ticker: Ticker) -> None:
        self._ticker = weakref.ref(ticker)

    def __call__(self, jump: TimeJump) -> None:
        t = self._ticker()
        if t is None:
            return
        try:
            t._on_jump(jump)
        except InvalidHandle:  # its wake timer was destroyed with the node
            t._wake = None


def _held_handles(clock: Clock) -> set:
    """The jump handles registered by tickers on ``clock``, kept alive by the clock."""
    return vars(clock).setdefault("_blimp_snn_ticker_handles", set())


def _release(clock: Clock, handle: JumpHandle) -> None:
    """Unregister ``handle`` and let it go."""
    _held_handles(clock).discard(handle)
    try:
        handle.unregister()
    except InvalidHandle:  # (the clock is being destroyed: its callbacks go with it)
        pass
