"""The controller's input gate: when a tick may fly, and when the controller starts afresh.

One definition for the ``controller`` node (live) and for offline analysis of its
recordings (re-evaluation, datasets from flights), so both read a fault the same way.

Rule (never a stale command): each tick looks at the newest range reading. It is refused
(the node then publishes 0 V and nothing else) when there is no reading yet, when it
arrived more than ``stale_timeout_s`` ago (receipt time on the node clock), or when it is
not inside ``[min_range_m, max_range_m]`` (REP-117 ``-inf``/``+inf``/``NaN`` never are);
likewise before the first valid setpoint. A non-finite or out-of-range setpoint is ignored
(the previous one stays). While refused the controller is not stepped; if its last flown
tick is ``reset_after_s`` or more before this one it is reset before its next step:
integral and network state from before a long gap describe a blimp that has since sunk,
while a short dropout keeps the integral that holds the blimp up. The gap is measured
between flown ticks, as offline below, so it also counts time in which no tick ran at all
(a stalled process, the clock jumping ahead); a clock set back (a restarted simulation)
resets too. (Until 2026-12-17 it was measured from the first refused tick: a 1 h stall
with one stale tick after it kept the integral, and so did a sim restarted at t = 0.)

Offline, a recording shows the flown ticks only (``controller/error`` is published once per
flown tick), so a reset is where consecutive flown ticks are ``reset_after_s`` or more apart
(:func:`reset_flags`, :func:`reset_pieces`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STALE_TIMEOUT_S = 0.25
RESET_AFTER_S = 1.0
"""The controller node's default ``reset_after_s``: after a fault this long it starts afresh."""
MIN_RANGE_M, MAX_RANGE_M = 0.1, 12.0
"""The TFmini S's range; readings (and setpoints) outside it are invalid."""


@dataclass(frozen=True)
class Tick:
    """The gate's verdict for one tick."""

    fault: str
    """Why the tick may not fly ("" when it may)."""
    error: float = math.nan
    """setpoint - range, m (when it may fly)."""
    reset: bool = False
    """Reset the controller before this step (the fault before it lasted long enough)."""


@dataclass
class InputGate:
    """The newest range and setpoint, and the verdict of each tick (see the module doc)."""

    stale_timeout_s: float = STALE_TIMEOUT_S
    reset_after_s: float = RESET_AFTER_S
    min_range_m: float = MIN_RANGE_M
    max_range_m: float = MAX_RANGE_M
    range_m: float | None = None
    range_rx_s: float = -math.inf
    setpoint_m: float | None = None
    fault: str = "no range yet"
    last_flown_s: float | None = None
    """Time of the last flown tick (None: none yet; the node starts it at its start time)."""

    range_limits: tuple[float, float] | None = None
    """The last reading's own ``[min_range, max_range]`` (sensor_msgs/Range), when usable."""

    def valid_height(self, x: float) -> bool:
        return math.isfinite(x) and self.min_range_m <= x <= self.max_range_m

    def window(self) -> tuple[float, float]:
        """Where a reading is valid: this gate's window within the reading's own limits.
        Why both: sensor_msgs/Range says a value outside its ``[min_range, max_range]``
        is to be discarded, and a sensor that marks 10 m beyond its 8 m reach gave full
        down thrust (and 0.2 m under its 0.3 m, +3 V)."""
        lo, hi = self.min_range_m, self.max_range_m
        if self.range_limits is not None:
            lo, hi = max(lo, self.range_limits[0]), min(hi, self.range_limits[1])
        return lo, hi

    def valid_range(self) -> bool:
        lo, hi = self.window()
        return self.range_m is not None and math.isfinite(self.range_m) and lo <= self.range_m <= hi

    def on_range(self, range_m: float, now: float,
                 limits: tuple[float, float] | None = None) -> bool:  # fmt: skip
        """Take a reading received at ``now``, with its message's own ``limits`` (ignored
        unless finite, >= 0 and increasing: a publisher that leaves them 0 sets none);
        whether it is valid."""
        self.range_m, self.range_rx_s = float(range_m), now
        ok = limits is not None and all(math.isfinite(x) for x in limits)
        self.range_limits = (float(limits[0]), float(limits[1])) if (
            ok and 0.0 <= limits[0] < limits[1]) else None  # type: ignore[index]
        return self.valid_range()

    def on_setpoint(self, setpoint_m: float) -> bool:
        """Take a setpoint if it is valid (else keep the last one); whether it was taken."""
        if not self.valid_height(setpoint_m):
            return False
        self.setpoint_m = float(setpoint_m)
        return True

    def input_fault(self, now: float) -> str:
        """Why a tick at ``now`` may not fly ("" when the inputs are usable)."""
        if self.range_m is None:
            return "no range yet"
        age = now - self.range_rx_s
        if not 0.0 <= age <= self.stale_timeout_s:
            return f"range stale ({age:.2f} s old, limit {self.stale_timeout_s} s)"
        if not self.valid_range():
            lo, hi = self.window()
            own = (" within the reading's own min_range/max_range"
                   if (lo, hi) != (self.min_range_m, self.max_range_m) else "")  # fmt: skip
            return f"invalid range {self.range_m} m (valid: [{lo}, {hi}] m{own})"
        if self.setpoint_m is None:
            return "no setpoint yet"
        return ""

    def tick(self, now: float) -> Tick:
        """The verdict at ``now``; it updates the fault state (call once per tick)."""
        fault = self.input_fault(now)
        if fault:
            self.fault = fault
            return Tick(fault)
        last = self.last_flown_s
        reset = last is not None and (now - last >= self.reset_after_s or now < last)
        self.fault, self.last_flown_s = "", now
        return Tick("", self.setpoint_m - self.range_m, reset)


def reset_flags(t: np.ndarray, reset_after_s: float = RESET_AFTER_S) -> np.ndarray:
    """Per flown tick (times ``t``): whether the controller was reset before it."""
    return np.concatenate([[False], np.diff(t) >= reset_after_s])


def reset_pieces(
    t: np.ndarray, e: np.ndarray, reset_after_s: float = RESET_AFTER_S
) -> list[tuple[float, np.ndarray]]:
    """Split a flown error signal where the controller was reset: (start time, samples).

    Shorter gaps (refused ticks) do not split: the controller was not stepped and kept its
    state, so the samples on either side are consecutive controller steps.
    """
    cuts = np.flatnonzero(reset_flags(t, reset_after_s))
    return [(float(tt[0]), ee) for tt, ee in zip(np.split(t, cuts), np.split(e, cuts), strict=True)
            if ee.size]  # fmt: skip
