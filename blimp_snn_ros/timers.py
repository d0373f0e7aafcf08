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
never ran the even ones; the SingleThreadedExecutor ran each once. In a paced
``blimp-snn sim`` at 30x the controller's timer was called early 312 times in 2,022 ticks;
in lockstep, under load, a lost control tick stalled the simulator for its 1 s timeout.
Dropping the early calls and resetting the timer back onto its schedule fed the executor
more of the same events: at 10x the motor's timer was then called early ~470,000 times.

So on simulated time (``use_sim_time`` true when the ticker is made) a :class:`Ticker`
does not use a ROS-time timer: a jump callback on the node clock (called as each /clock
update sets the time, as rclpy's own ``Clock.sleep_until`` waits) starts a one-shot wake
when the time has reached the next tick, and the wake's callback, an ordinary executor
callback (its exceptions reach ``spin`` as a timer's do), runs the tick if it is still
due. The wake is a steady-clock timer of 1 us reset from the jump callback (the
EventsExecutor takes no guard conditions; steady time does not jump, so it is not
affected), cancelled by its own callback.

Ticks fall on the grid of the ticker's start time plus whole periods; a jump over several
periods runs one tick and skips the rest, and a clock set back (a restarted simulation)
starts the grid again one period later, as rcl's timers do. On wall time it
is an ordinary timer (not affected). The choice is made once: a node whose
``use_sim_time`` changes later keeps the kind it started with.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.clock import Clock, ClockType, JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.node import Node

SIM_TIME = "use_sim_time"
WAKE_S = 1e-6
"""Period of the one-shot wake timer: as soon as the executor gets to it."""


def on_sim_time(node: Node) -> bool:
    """Whether the node runs on simulated time (its ``use_sim_time`` parameter)."""
    return node.has_parameter(SIM_TIME) and node.get_parameter(SIM_TIME).value is True


class Ticker:
    """``callback`` every ``period_s`` of the node clock (see the module docstring)."""

    def __init__(self, node: Node, period_s: float, callback: Callable[[], Any]) -> None:
        self.node, self.callback = node, callback
        self.period_ns = round(period_s * 1e9)
        if self.period_ns <= 0:
            raise ValueError(f"a ticker needs a period > 0 s, got {period_s!r}")
        self.sim = on_sim_time(node)
        self.timer = None if self.sim else node.create_timer(period_s, callback)
        self._wake = self._jump = None
        if self.sim:
            self._clock = node.get_clock()
            now = self._clock.now().nanoseconds
            self._last_ns, self._next_ns = now, now + self.period_ns
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self._wake = node.create_timer(WAKE_S, self._on_wake, clock=steady, autostart=False)
            self._jump = self._clock.create_jump_callback(
                JumpThreshold(min_forward=Duration(nanoseconds=1),
                              min_backward=Duration(nanoseconds=-1), on_clock_change=True),
                post_callback=self._on_jump,
            )  # fmt: skip

    def _on_jump(self, jump: TimeJump) -> None:
        """Called where the clock was set (inside rcl): only wake the executor, never run
        user code here (an exception could not leave through rcl)."""
        wake = self._wake
        if wake is not None and (jump.delta.nanoseconds < 0
                                 or self._clock.now().nanoseconds >= self._next_ns):  # fmt: skip
            wake.reset()

    def _on_wake(self) -> None:
        if self._wake is None:
            return
        self._wake.cancel()  # (one-shot: the next jump due starts it again)
        now = self._clock.now().nanoseconds
        if now < self._last_ns:  # set back: a new grid, one period on
            self._next_ns = now + self.period_ns
        self._last_ns = now
        if now < self._next_ns:
            return  # (a wake for a tick already run: several jumps before this callback)
        behind = (now - self._next_ns) // self.period_ns  # periods jumped over: skipped
        self._next_ns += (behind + 1) * self.period_ns
        self.callback()

    def cancel(self) -> None:
        """No further ticks."""
        if self.timer is not None:
            self.timer.cancel()
        if self._jump is not None:
            self._jump.unregister()
            self._jump = None
        if self._wake is not None:
            wake, self._wake = self._wake, None
            wake.cancel()
            self.node.destroy_timer(wake)
