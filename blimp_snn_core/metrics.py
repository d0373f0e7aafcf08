"""Step-response metrics of a closed-loop run, per setpoint step and summarised.

A run is cut at the schedule's boundaries; step j goes from the previous setpoint (the
start altitude for the first step) to ``levels[j]`` and lasts until the next boundary.
With Delta = target - start and y the altitude (true or measured, caller's choice):

* rise time: t(first y reaching start + 0.9 Delta) - t(first reaching start + 0.1 Delta), s;
* overshoot: max over the step of (y - target) sign(Delta), floored at 0, m; also / |Delta|;
* settling time: from the step's start until y last leaves target +- ``band_m`` (5 cm by
  default: a fixed band, because 5 % of a 0.5 m step is 2.5 cm, close to the lidar's
  noise), s; NaN if y is outside the band at the step's end;
* steady-state error: mean |ref - y| over the last ``window_s`` (10 s, as the paper);
  the signed mean is kept too (``ss_bias_m``);
* oscillation: half the peak-to-peak of ref - y over the same last window, m;
* effort: mean |u| over the step, V.

Steps smaller than ``min_step_m`` are holds: they get steady-state figures but no rise,
overshoot or settling, and are left out of the up/down summaries.

Over a whole schedule (:func:`schedule_figures`) every setpoint is a "hold" in the sense
of the issue's targets: the steady-state error is averaged over all of them (and the worst
one kept), overshoot is the largest over the up and over the down steps separately (the
paper quotes 14 cm up / 20 cm down for its PID). :func:`contact` counts the ticks spent
at the floor or the ceiling after take-off, which a mean error would hide.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from blimp_snn_core.closed_loop import ClosedLoopResult

FIGURES = (
    "rise_time_s",
    "overshoot_m",
    "overshoot_frac",
    "settling_time_s",
    "ss_error_m",
    "ss_bias_m",
    "oscillation_m",
    "effort_v",
)


@dataclass(frozen=True)
class StepMetrics:
    """Figures of one setpoint step (NaN where a figure does not apply or never happened)."""

    index: int
    t_start_s: float
    start_m: float
    target_m: float
    direction: str
    """'up', 'down' or 'hold'."""
    rise_time_s: float
    overshoot_m: float
    overshoot_frac: float
    settling_time_s: float
    ss_error_m: float
    ss_bias_m: float
    oscillation_m: float
    effort_v: float


def step_metrics(
    t: np.ndarray,
    reference: np.ndarray,
    altitude: np.ndarray,
    command: np.ndarray,
    boundaries: np.ndarray,
    *,
    h0: float | None = None,
    band_m: float = 0.05,
    window_s: float = 10.0,
    min_step_m: float = 0.01,
) -> list[StepMetrics]:
    """Metrics of every step; ``h0`` is the start altitude (default: the first setpoint)."""
    t, ref, y, u = (np.asarray(a, dtype=np.float64) for a in (t, reference, altitude, command))
    n = t.size
    dt = float(t[1] - t[0]) if n > 1 else 1.0
    bounds = [int(b) for b in boundaries] + [n]
    previous = float(ref[0]) if h0 is None else float(h0)
    out: list[StepMetrics] = []
    for j in range(len(bounds) - 1):
        a, b = bounds[j], bounds[j + 1]
        target = float(ref[a])
        delta = target - previous
        ys, es = y[a:b], ref[a:b] - y[a:b]
        tail = es[max(0, ys.size - max(1, round(window_s / dt))) :]
        rise = over = frac = settle = math.nan
        direction = "hold"
        if abs(delta) >= min_step_m:
            direction = "up" if delta > 0 else "down"
            progress = (ys - previous) / delta
            rise = _first(progress >= 0.9, dt) - _first(progress >= 0.1, dt)
            over = float(np.max((ys - target) * math.copysign(1.0, delta)))
            over = max(0.0, over) if not math.isnan(over) else math.nan  # (max(0, nan) is 0)
            frac = over / abs(delta)
            outside = np.flatnonzero(np.abs(ys - target) > band_m)
            if outside.size == 0:
                settle = 0.0
            elif outside[-1] < ys.size - 1:
                settle = (outside[-1] + 1) * dt
        out.append(
            StepMetrics(
                index=j,
                t_start_s=float(t[a]),
                start_m=previous,
                target_m=target,
                direction=direction,
                rise_time_s=rise,
                overshoot_m=over,
                overshoot_frac=frac,
                settling_time_s=settle,
                ss_error_m=float(np.mean(np.abs(tail))),
                ss_bias_m=float(np.mean(tail)),
                oscillation_m=0.5 * float(np.max(tail) - np.min(tail)),
                effort_v=float(np.mean(np.abs(u[a:b]))),
            )
        )
        previous = target
    return out


def _first(mask: np.ndarray, dt: float) -> float:
    """Time of the first True in ``mask`` from its start, s (NaN if none)."""
    idx = np.flatnonzero(mask)
    return float(idx[0]) * dt if idx.size else math.nan


def result_metrics(
    result: ClosedLoopResult, *, signal: str = "altitude", **kwargs: float
) -> list[StepMetrics]:
    """:func:`step_metrics` of a run, on the true ``altitude`` or the ``measured`` one."""
    if signal not in ("altitude", "measured"):
        raise ValueError("signal must be 'altitude' or 'measured'")
    return step_metrics(
        result.t,
        result.reference,
        getattr(result, signal),
        result.command,
        result.boundaries,
        h0=result.h0,
        **kwargs,
    )


def summarize(steps: list[StepMetrics]) -> dict[str, dict[str, float]]:
    """Mean of each figure over up steps, down steps, all steps and holds (NaNs skipped).

    Each group also holds ``n`` (its number of steps) and ``max_overshoot_m``; groups
    without steps are left out.
    """
    groups = {
        "up": [s for s in steps if s.direction == "up"],
        "down": [s for s in steps if s.direction == "down"],
        "steps": [s for s in steps if s.direction != "hold"],
        "hold": [s for s in steps if s.direction == "hold"],
    }
    out: dict[str, dict[str, float]] = {}
    for name, members in groups.items():
        if not members:
            continue
        row: dict[str, float] = {"n": float(len(members))}
        for fig in FIGURES:
            vals = [v for v in (asdict(s)[fig] for s in members) if not math.isnan(v)]
            row[fig] = float(np.mean(vals)) if vals else math.nan
        overs = [s.overshoot_m for s in members if not math.isnan(s.overshoot_m)]
        row["max_overshoot_m"] = max(overs) if overs else math.nan
        out[name] = row
    return out


def format_table(
    steps: list[StepMetrics], summary: dict[str, dict[str, float]] | None = None
) -> str:
    """Plain-text table: one row per step, then the up / down / all means."""
    head = (
        f"{'step':>5} {'dir':>5} {'from->to m':>11} {'rise s':>7} {'overshoot cm':>13} "
        f"{'settle s':>8} {'ss|e| cm':>8} {'osc +-cm':>8} {'|u| V':>6}"
    )
    lines = [head, "-" * len(head)]
    for s in steps:
        lines.append(
            f"{s.index:>5} {s.direction:>5} {s.start_m:>5.2f}->{s.target_m:<4.2f} "
            f"{_num(s.rise_time_s, 1):>7} {_over(s.overshoot_m, s.overshoot_frac):>13} "
            f"{_num(s.settling_time_s, 1):>8} {_num(100 * s.ss_error_m, 1):>8} "
            f"{_num(100 * s.oscillation_m, 1):>8} {_num(s.effort_v, 2):>6}"
        )
    summary = summarize(steps) if summary is None else summary
    if summary:
        lines.append("-" * len(head))
    for name, row in summary.items():
        lines.append(
            f"{'mean':>5} {name:>5} {'n=' + str(int(row['n'])):>11} "
            f"{_num(row['rise_time_s'], 1):>7} "
            f"{_over(row['overshoot_m'], row['overshoot_frac']):>13} "
            f"{_num(row['settling_time_s'], 1):>8} {_num(100 * row['ss_error_m'], 1):>8} "
            f"{_num(100 * row['oscillation_m'], 1):>8} {_num(row['effort_v'], 2):>6}"
        )
    return "\n".join(lines)


def _num(x: float, digits: int) -> str:
    return "-" if math.isnan(x) else f"{x:.{digits}f}"


def _over(m: float, frac: float) -> str:
    return "-" if math.isnan(m) else f"{100 * m:.1f} ({100 * frac:.0f}%)"


CONTACT_TOL_M = 1e-6
"""A tick is at a limit when the true altitude is this close to it (the plant holds h at
the limit, but the last substep can leave it a hair above)."""
TAKEOFF_CLEARANCE_M = 0.01
"""A run has taken off at its first tick more than this above the floor: one count of the
TFmini S (it reports whole centimetres), so a lift the controller cannot even see is not
flight. Why not the first tick above the floor at all: a blimp whose thrust builds slowly
(thrust exponent 2.0) lifts 2 mm, settles back for a tick and then climbs; counted as
contact after take-off, that failed the PID and run 42 on that case (1 of 5 seeds each).
The choice: a lift of up to 1 cm that falls back is not contact (run 38's take-offs at
-10 g and thrust exponent 2.0, 5 of 5 seeds each before); a hop of more than 1 cm back
onto the floor is (run 38's 1.9 cm hop and 3 s back on the floor, docs/training.md)."""


@dataclass(frozen=True)
class Contact:
    """Ticks at the floor or the ceiling after take-off (the first tick
    :data:`TAKEOFF_CLEARANCE_M` above the floor)."""

    floor_ticks: int
    ceiling_ticks: int
    takeoff_index: int
    """First tick clear of the floor; -1 if the run never cleared it (then every tick counts)."""
    first_contact_index: int
    """First tick at a limit after take-off; -1 if none."""

    @property
    def ticks(self) -> int:
        return self.floor_ticks + self.ceiling_ticks

    @property
    def touched(self) -> bool:
        return self.ticks > 0


def contact(
    altitude: np.ndarray, floor_m: float, ceiling_m: float | None, *,
    tol_m: float = CONTACT_TOL_M,
    clearance_m: float = TAKEOFF_CLEARANCE_M,
    limit: np.ndarray | None = None,
) -> Contact:  # fmt: skip
    """Count ticks with the true altitude within ``tol_m`` of the floor or the ceiling, or
    (``limit``, the plant's per-tick ``state["limit"]``: -1 floor, +1 ceiling) whose
    period touched one between ticks.

    The blimp model holds h exactly at a limit, so a small tolerance finds every tick
    there; ticks before take-off (a run that starts on the floor; take-off is the first
    tick ``clearance_m`` above it) are not contact, but a run that never takes off spends
    all of it on the floor and counts every tick, so a controller too weak to lift the
    blimp cannot pass as contact-free.
    """
    h = np.asarray(altitude, dtype=np.float64)
    at_floor = h <= floor_m + tol_m
    at_ceiling = h >= ceiling_m - tol_m if ceiling_m is not None else np.zeros(h.size, bool)
    airborne = np.flatnonzero(h > floor_m + clearance_m)
    if airborne.size == 0:
        return Contact(int(h.size), 0, -1, 0 if h.size else -1)
    k0 = int(airborne[0])
    if limit is not None:  # (not at k0: the period that ends there began before take-off)
        lim = np.asarray(limit, dtype=np.float64)
        at_floor[k0 + 1:] |= lim[k0 + 1:] < 0
        at_ceiling[k0 + 1:] |= lim[k0 + 1:] > 0
    fl, ce = at_floor[k0:], at_ceiling[k0:]
    hits = np.flatnonzero(fl | ce)
    return Contact(
        floor_ticks=int(fl.sum()),
        ceiling_ticks=int(ce.sum()),
        takeoff_index=k0,
        first_contact_index=int(k0 + hits[0]) if hits.size else -1,
    )


SCHEDULE_FIGURES = (
    "ss_error_m",
    "ss_error_worst_m",
    "overshoot_up_m",
    "overshoot_down_m",
    "max_overshoot_m",
    "settling_time_s",
    "settling_worst_s",
    "unsettled_steps",
    "effort_v",
)


def schedule_figures(steps: list[StepMetrics]) -> dict[str, float]:
    """The figures of a whole run that the validation targets use (NaN where none apply).

    ss_error_m: mean over every setpoint of its steady-state error (holds included, since
    a target counts each hold); ss_error_worst_m: the worst one. overshoot_up_m /
    overshoot_down_m: the largest over the up / down steps; max_overshoot_m: the larger
    of the two. settling_time_s / settling_worst_s: mean / largest over the steps that
    settled; unsettled_steps: steps still outside the band at their end.
    """

    def largest(vals: list[float]) -> float:
        vals = [v for v in vals if not math.isnan(v)]
        return max(vals) if vals else math.nan

    moves = [s for s in steps if s.direction != "hold"]
    ss = [s.ss_error_m for s in steps]
    up = largest([s.overshoot_m for s in moves if s.direction == "up"])
    down = largest([s.overshoot_m for s in moves if s.direction == "down"])
    settled = [s.settling_time_s for s in moves if not math.isnan(s.settling_time_s)]
    return {
        "ss_error_m": float(np.mean(ss)) if ss else math.nan,
        "ss_error_worst_m": largest(ss),
        "overshoot_up_m": up,
        "overshoot_down_m": down,
        "max_overshoot_m": largest([up, down]),
        "settling_time_s": float(np.mean(settled)) if settled else math.nan,
        "settling_worst_s": max(settled) if settled else math.nan,
        "unsettled_steps": float(len(moves) - len(settled)),
        "effort_v": float(np.mean([s.effort_v for s in steps])) if steps else math.nan,
    }
