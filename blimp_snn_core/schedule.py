"""Setpoint schedules: piecewise-constant altitude references sampled at the control period.

Two kinds, both from the authors' datasets: a list of heights held for given durations
(the paper's 0.5 / 1.0 / 1.5 m held 70 s; the validation adds 1 m steps both ways), and a
seeded random schedule (heights in U(0.4, 1.8) m, consecutive heights 0.3-1.0 m apart,
each held U(20, 35) s).
"""

from __future__ import annotations

import reprlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.inputs import is_finite_number

PAPER_LEVELS_M = (0.5, 1.0, 1.5, 1.0, 0.5)
"""Up and down through the paper's 0.5 / 1.0 / 1.5 m setpoints."""
PAPER_HOLD_S = 70.0
VALIDATION_LEVELS_M = (0.5, 1.0, 1.5, 0.5, 1.5, 1.0, 0.5)
"""The validation's schedule (issue 9): the paper's 0.5 m steps plus 1 m steps both ways,
each level held :data:`VALIDATION_HOLD_S`."""
VALIDATION_HOLD_S = 70.0
MAX_HOLD_S = 1e6
"""Longest hold of one level, s: the setpoint node's ``hold_s`` limit (about 11.6 days), so a
schedule the node refuses is refused here too; longer is a typo, not an experiment."""
MAX_TICKS = 100_000_000
"""Most ticks of one schedule: its reference alone is 800 MB of float64, and a run records
several such arrays; beyond this a run is a mistake that would exhaust memory, not a test."""


@dataclass(frozen=True)
class Schedule:
    """A reference sampled at ``dt``: ``reference[k]`` applies from t = k dt.

    ``boundaries[j]`` is the tick at which setpoint ``levels[j]`` starts (the first is 0);
    metrics use them to cut the run into steps.
    """

    dt: float
    reference: np.ndarray
    boundaries: np.ndarray
    levels: np.ndarray

    @property
    def n(self) -> int:
        """Number of control ticks."""
        return int(self.reference.size)

    @property
    def duration_s(self) -> float:
        return self.n * self.dt

    @property
    def t(self) -> np.ndarray:
        """Tick times, s."""
        return np.arange(self.n) * self.dt

    def at(self, t: float) -> float:
        """The reference as a function of time (held after the end), m."""
        k = min(max(int(np.floor(t / self.dt + 1e-9)), 0), self.n - 1)
        return float(self.reference[k])


def _from_segments(levels: Sequence[float], ticks: Sequence[int], dt: float) -> Schedule:
    lv = np.asarray(levels, dtype=np.float64)
    nt = np.asarray(ticks, dtype=np.int64)
    ref = np.repeat(lv, nt)
    bounds = np.concatenate([[0], np.cumsum(nt)[:-1]]).astype(np.int64)
    return Schedule(dt=float(dt), reference=ref, boundaries=bounds, levels=lv)


def step_schedule(
    levels: Sequence[float] = PAPER_LEVELS_M,
    hold_s: float | Sequence[float] = PAPER_HOLD_S,
    dt: float = 0.1,
) -> Schedule:
    """Hold each height of ``levels`` (m) for ``hold_s`` (one value or one per level), s.

    Everything is checked before any tick is counted: a NaN or infinite hold cannot be
    rounded to ticks, and a huge one would allocate the whole reference array at once.
    """
    if not (is_finite_number(dt) and dt > 0):
        problem = f"must be a finite number > 0 s, got {reprlib.repr(dt)}"
        raise ConfigError("schedule", "dt", problem)
    if len(levels) == 0:
        raise ConfigError("schedule", "levels", "needs at least one height")
    if not all(is_finite_number(x) for x in levels):
        raise ConfigError("schedule", "levels", "heights must be finite")
    holds = [hold_s] * len(levels) if np.isscalar(hold_s) else list(hold_s)
    if len(holds) != len(levels):
        raise ConfigError("schedule", "hold_s", "needs one duration per level")
    for h in holds:
        if not (is_finite_number(h) and 0 < h <= MAX_HOLD_S):
            problem = f"each hold must be a number in (0, {MAX_HOLD_S:g}] s, got {reprlib.repr(h)}"
            raise ConfigError("schedule", "hold_s", problem)
    ticks = [round(float(h) / dt) for h in holds]
    if min(ticks) < 1:
        raise ConfigError("schedule", "hold_s", f"each hold must last at least dt = {dt} s")
    if sum(ticks) > MAX_TICKS:
        problem = f"{sum(ticks)} ticks of dt = {dt} s in all; at most {MAX_TICKS} fit in memory"
        raise ConfigError("schedule", "hold_s", problem)
    return _from_segments([float(x) for x in levels], ticks, dt)


def random_schedule(
    duration_s: float,
    seed: int | None = None,
    *,
    dt: float = 0.1,
    height_range_m: tuple[float, float] = (0.4, 1.8),
    step_range_m: tuple[float, float] = (0.3, 1.0),
    hold_range_s: tuple[float, float] = (20.0, 35.0),
) -> Schedule:
    """Random heights held random durations, seeded; the last hold is cut at ``duration_s``.

    Each height is uniform in ``height_range_m`` subject to lying ``step_range_m`` from
    the previous one (rejection sampling, so heights stay uniform over the feasible set).
    """
    lo, hi = height_range_m
    smin, smax = step_range_m
    if not (lo < hi and 0 <= smin <= smax and smin <= (hi - lo) / 2):
        # smin <= half the range guarantees every height has a feasible next one
        raise ConfigError("schedule", "step_range_m", "minimum step exceeds half the range")
    finite = is_finite_number(duration_s)
    if not (0 < hold_range_s[0] <= hold_range_s[1] and finite and duration_s >= dt):
        raise ConfigError("schedule", "hold_range_s", "holds and duration must be positive")
    rng = np.random.default_rng(seed)
    n_total = round(duration_s / dt)
    levels: list[float] = [float(rng.uniform(lo, hi))]
    ticks: list[int] = []
    while True:
        ticks.append(max(1, round(float(rng.uniform(*hold_range_s)) / dt)))
        if sum(ticks) >= n_total:
            ticks[-1] -= sum(ticks) - n_total
            break
        while True:
            h = float(rng.uniform(lo, hi))
            if smin <= abs(h - levels[-1]) <= smax:
                break
        levels.append(h)
    return _from_segments(levels, ticks, dt)
