"""Closed-loop validation: controllers on the simulated blimp, its variations and unseen blimps.

A controller is only as good as its worst plausible blimp. :func:`run_validation` flies
every controller over :data:`~blimp_snn_core.schedule.VALIDATION_LEVELS_M` (0.5, 1.0,
1.5, 0.5, 1.5, 1.0, 0.5 m, 70 s each: 0.5 m and 1 m steps both ways, since a large
downward step is where the servo reversal bites) on every case of :data:`CASES`, several
noise seeds each (the same seeds for every controller, so the PID flies the same runs):

* the default negatively buoyant blimp and the neutral one;
* the variations of :data:`VARIANTS` (mass and drag +-30 %, buoyancy -10 / -2 / +1 g,
  servo reversal 0.3 / 1.0 s, lidar noise 3 cm, one extra sample of sensor delay);
* "unseen" cases no training run randomises: thrust exponent 1.2 and 2.0, motor lag x3,
  a helium leak (buoyancy drifting -3 g over 300 s), a step force (-2 gf from t = 105 s)
  and two extra samples of sensor delay. The time-varying ones drive the Blimp's public
  ``net_buoyancy_n`` / ``disturbance_n`` from :class:`DrivenBlimp`, so the plant model
  itself (mirrored by a compiled simulator) stays untouched.

Figures are taken on the true altitude (:func:`~blimp_snn_core.metrics.schedule_figures`,
:func:`~blimp_snn_core.metrics.contact`), averaged over seeds, and judged by
:func:`judge` against the issue's targets, relative to the PID on the same runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import multiprocessing as mp
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blimp_snn_core.closed_loop import ClosedLoopResult, run_closed_loop
from blimp_snn_core.control import Controller
from blimp_snn_core.jsonable import jsonable
from blimp_snn_core.metrics import (
    SCHEDULE_FIGURES,
    contact,
    result_metrics,
    schedule_figures,
    summarize,
)
from blimp_snn_core.plants import Blimp, BlimpParams, Plant, load_blimp_params
from blimp_snn_core.plants.params import GRAM_FORCE_N, default_blimp_params
from blimp_snn_core.schedule import (
    PAPER_HOLD_S,
    PAPER_LEVELS_M,
    VALIDATION_HOLD_S,
    VALIDATION_LEVELS_M,
    step_schedule,
)


def _dyn(p: BlimpParams, **kw) -> BlimpParams:
    return dataclasses.replace(p, dynamics=dataclasses.replace(p.dynamics, **kw))


def _act(p: BlimpParams, **kw) -> BlimpParams:
    return dataclasses.replace(p, actuator=dataclasses.replace(p.actuator, **kw))


def _lid(p: BlimpParams, **kw) -> BlimpParams:
    return dataclasses.replace(p, lidar=dataclasses.replace(p.lidar, **kw))


def _drag(p: BlimpParams, f: float) -> BlimpParams:
    d = p.dynamics
    return _dyn(p, drag_linear_n_per_mps=d.drag_linear_n_per_mps * f,
                drag_quadratic_n_per_mps2=d.drag_quadratic_n_per_mps2 * f)  # fmt: skip


VARIANTS: dict[str, Callable[[BlimpParams], BlimpParams]] = {
    "default": lambda p: p,
    "mass -30%": lambda p: _dyn(p, mass_kg=p.dynamics.mass_kg * 0.7,
                                added_mass_kg=p.dynamics.added_mass_kg * 0.7),
    "mass +30%": lambda p: _dyn(p, mass_kg=p.dynamics.mass_kg * 1.3,
                                added_mass_kg=p.dynamics.added_mass_kg * 1.3),
    "drag -30%": lambda p: _drag(p, 0.7),
    "drag +30%": lambda p: _drag(p, 1.3),
    "buoyancy -10 g": lambda p: _dyn(p, net_buoyancy_g=-10.0),
    "buoyancy -2 g": lambda p: _dyn(p, net_buoyancy_g=-2.0),
    "buoyancy +1 g": lambda p: _dyn(p, net_buoyancy_g=1.0),
    "servo 0.3 s": lambda p: _act(p, servo_reversal_time_s=0.3),
    "servo 1.0 s": lambda p: _act(p, servo_reversal_time_s=1.0),
    "lidar noise 3 cm": lambda p: _lid(p, noise_sigma_m=0.03),
    "sensor delay +1": lambda p: _lid(p, delay_samples=p.lidar.delay_samples + 1),
}  # fmt: skip
"""Static variations of the default blimp's constants (the training randomisation's range)."""

FIGURES = ("rise_time_s", "overshoot_m", "ss_error_m", "oscillation_m")


# -- time-varying forces --------------------------------------------------------------


@dataclass(frozen=True)
class Ramp:
    """An offset (grams-force) going linearly from 0 to ``delta_g`` over start..start + duration."""

    delta_g: float
    start_s: float
    duration_s: float

    def __call__(self, t: float) -> float:
        return self.delta_g * min(max((t - self.start_s) / self.duration_s, 0.0), 1.0)


@dataclass(frozen=True)
class Step:
    """An offset (grams-force) of 0 before ``start_s`` and ``delta_g`` from then on."""

    delta_g: float
    start_s: float

    def __call__(self, t: float) -> float:
        return self.delta_g if t >= self.start_s - 1e-9 else 0.0


@dataclass(frozen=True)
class Hold:
    """An offset (grams-force) of ``delta_g`` until ``end_s``, 0 from then on: a hand or a
    tether holding the blimp, then letting go."""

    delta_g: float
    end_s: float

    def __call__(self, t: float) -> float:
        return self.delta_g if t < self.end_s - 1e-9 else 0.0


class DrivenBlimp:
    """A :class:`Blimp` whose net buoyancy and disturbance force follow functions of time.

    Before each control period starting at t = k dt it sets the Blimp's public
    ``net_buoyancy_n`` (the preset's plus ``buoyancy_offset(t)``) and ``disturbance_n``
    (``disturbance(t)``), both in grams-force, which blimp.py allows between steps; the
    plant model itself is not changed, so a compiled mirror of it needs no new terms.
    """

    def __init__(
        self,
        blimp: Blimp,
        *,
        buoyancy_offset: Callable[[float], float] | None = None,
        disturbance: Callable[[float], float] | None = None,
    ) -> None:
        self.blimp = blimp
        self.dt = blimp.dt
        self.params = blimp.params
        self._buoyancy_g = blimp.params.dynamics.net_buoyancy_g
        self._offset = buoyancy_offset
        self._disturbance = disturbance
        self._k = 0
        self._apply()

    def _apply(self) -> None:
        t = self._k * self.dt
        offset = self._offset(t) if self._offset is not None else 0.0
        self.blimp.net_buoyancy_n = (self._buoyancy_g + offset) * GRAM_FORCE_N
        dist = self._disturbance(t) if self._disturbance is not None else 0.0
        self.blimp.disturbance_n = dist * GRAM_FORCE_N

    def reset(self, h0: float = 0.0) -> float:
        """At rest at ``h0`` with the clock (and so the forces) back at t = 0."""
        self._k = 0
        self._apply()
        return self.blimp.reset(h0)

    def step(self, u: float) -> float:
        """One period with the forces of its start time; returns the lidar reading."""
        self._apply()
        y = self.blimp.step(u)
        self._k += 1
        return y

    @property
    def true_altitude(self) -> float:
        return self.blimp.true_altitude

    @property
    def state(self) -> dict[str, float]:
        """The Blimp's state plus the forces applied in the period that starts now, N."""
        self._apply()
        return {**self.blimp.state, "net_buoyancy_n": self.blimp.net_buoyancy_n,
                "disturbance_n": self.blimp.disturbance_n}  # fmt: skip


# -- cases ----------------------------------------------------------------------------


def _same(p: BlimpParams) -> BlimpParams:
    return p


@dataclass(frozen=True)
class Case:
    """One blimp to fly: a buoyancy preset, a change of its constants, optional forces."""

    name: str
    description: str
    buoyancy: str = "negative"
    change: Callable[[BlimpParams], BlimpParams] = _same
    buoyancy_offset: Ramp | Step | None = None
    disturbance: Ramp | Step | Hold | None = None
    unseen: bool = False
    """True for a blimp no training run's randomisation covers."""

    def params(self, path: str | Path | None = None) -> BlimpParams:
        base = default_blimp_params(self.buoyancy) if path is None else load_blimp_params(
            path, self.buoyancy)  # fmt: skip
        return self.change(base)

    def plant(self, params: BlimpParams, dt: float, seed: int) -> Plant:
        blimp = Blimp(params, dt=dt, seed=seed)
        if self.buoyancy_offset is None and self.disturbance is None:
            return blimp
        return DrivenBlimp(blimp, buoyancy_offset=self.buoyancy_offset,
                           disturbance=self.disturbance)  # fmt: skip


_DESCRIPTIONS = {
    "mass -30%": "mass and added mass x0.7",
    "mass +30%": "mass and added mass x1.3",
    "drag -30%": "linear and quadratic drag x0.7",
    "drag +30%": "linear and quadratic drag x1.3",
    "buoyancy -10 g": "net buoyancy -10 gf",
    "buoyancy -2 g": "net buoyancy -2 gf",
    "buoyancy +1 g": "net buoyancy +1 gf (lighter than air)",
    "servo 0.3 s": "servo reversal 0.3 s",
    "servo 1.0 s": "servo reversal 1.0 s",
    "lidar noise 3 cm": "lidar noise sigma 3 cm",
    "sensor delay +1": "one extra sample of lidar delay",
}

LEAK = Ramp(delta_g=-3.0, start_s=0.0, duration_s=300.0)
STEP_FORCE = Step(delta_g=-2.0, start_s=105.0)
"""Mid-way through the 1.0 m hold, 25 s before its steady-state window."""
HELD_G = 40.0
"""The held-down cases' downward force, grams-force: more than the rotors' 31 gf lift."""
HELD_DOWN = Hold(delta_g=-HELD_G, end_s=30.0)
"""40 gf down for the first 30 s (more than the rotors' 31 gf): the blimp stays on the
floor while the controller runs, then is let go. It asks for a clamped integrator: one
that winds up meanwhile overshoots the first setpoint on release (an unclamped spiking
integrator: 163-200 cm with ceiling contact; the PID's clamped one 112 cm, from 0.5 m
with a 1 m setpoint, docs/training.md)."""

HELD_DOWN_LONG = Hold(delta_g=-HELD_G, end_s=100.0)
"""As :data:`HELD_DOWN` for 100 s: long enough for the integral to reach its clamp (~45 s
on the floor), so on release only the PD part can stop the climb. Why a second case: at
30 s the integral is still short of its clamp, and a PD net that pushes down less than the
clamp pushes up (run 47's PD net, shipped until run 65: at most -2.4 V held for any e below -1 m,
against +3.3 V) passes it and climbs to the ceiling after 45 s or more (docs/training.md). Why
100 s: the release then falls 30 s before the steady-state window of its hold (the 1.0 m
one, 70-140 s), as the 30 s case's does in its own (0.5 m, 0-70 s), so the two cases
differ only in the integral's state on release."""

CASES: dict[str, Case] = {
    "default": Case("default", "negatively buoyant blimp (params/blimp.yaml, -5 gf)"),
    "neutral": Case("neutral", "neutrally buoyant blimp (preset neutral, 0 gf)", "neutral"),
    **{n: Case(n, _DESCRIPTIONS[n], change=f) for n, f in VARIANTS.items() if n != "default"},
    "thrust exponent 1.2": Case("thrust exponent 1.2", "rotor thrust ~ V^1.2 (shipped 1.5)",
                                change=lambda p: _act(p, thrust_exponent=1.2), unseen=True),
    "thrust exponent 2.0": Case("thrust exponent 2.0", "rotor thrust ~ V^2.0 (shipped 1.5)",
                                change=lambda p: _act(p, thrust_exponent=2.0), unseen=True),
    "motor lag x3": Case("motor lag x3", "motor time constant x3",
                         change=lambda p: _act(p, motor_time_constant_s=3
                                               * p.actuator.motor_time_constant_s), unseen=True),
    "helium leak": Case("helium leak", "net buoyancy drifting linearly by -3 gf over 0-300 s, "
                        "then held", buoyancy_offset=LEAK, unseen=True),
    "step force": Case("step force", "downward force of 2 gf from t = 105 s on",
                       disturbance=STEP_FORCE, unseen=True),
    "held down 30 s": Case("held down 30 s", "held on the floor by 40 gf for the first 30 s, "
                           "then let go", disturbance=HELD_DOWN, unseen=True),
    "held down 100 s": Case("held down 100 s", "held on the floor by 40 gf for the first "
                            "100 s (the integral at its clamp), then let go",
                            disturbance=HELD_DOWN_LONG),
    "sensor delay +2": Case("sensor delay +2", "two extra samples of lidar delay",
                            change=lambda p: _lid(p, delay_samples=p.lidar.delay_samples + 2),
                            unseen=True),
}  # fmt: skip
"""Every blimp the validation flies, in table order."""

QUICK_CASES = ("default", "neutral", "buoyancy -10 g", "thrust exponent 2.0", "helium leak",
               "step force")  # fmt: skip
QUICK_SEEDS = 2


# -- targets --------------------------------------------------------------------------

SS_TARGET_M = 0.03
SS_STRETCH_M = 0.02
SS_MARGIN_M = 0.01
OVERSHOOT_FACTOR = 1.25
OVERSHOOT_MARGIN_M = 0.03
_EPS = 1e-12


def judge(figs: dict[str, float], pid: dict[str, float], *, default: bool) -> dict[str, Any]:
    """Pass/fail of one controller on one case against the issue's targets.

    ``figs`` and ``pid`` hold the seed means ``ss_error_m`` and ``max_overshoot_m`` and the
    number of runs with contact ``contact_runs`` (of the controller and of the PID on the
    same runs). Default blimp: ss <= 3 cm, overshoot <= the PID's, no contact. Every other
    case: ss <= max(3 cm, PID + 1 cm), overshoot <= 1.25 PID + 3 cm, no contact. A NaN
    figure fails.
    """
    if default:
        ss_limit, over_limit = SS_TARGET_M, pid["max_overshoot_m"]
    else:
        ss_limit = max(SS_TARGET_M, pid["ss_error_m"] + SS_MARGIN_M)
        over_limit = OVERSHOOT_FACTOR * pid["max_overshoot_m"] + OVERSHOOT_MARGIN_M
    ss, over = figs["ss_error_m"], figs["max_overshoot_m"]
    out = {
        "ss_limit_m": ss_limit,
        "overshoot_limit_m": over_limit,
        "ss_ok": bool(ss <= ss_limit + _EPS),
        "overshoot_ok": bool(over <= over_limit + _EPS),
        "contact_ok": bool(figs["contact_runs"] == 0),
        "ss_stretch_ok": bool(ss <= SS_STRETCH_M + _EPS) if default else None,
    }
    out["pass"] = out["ss_ok"] and out["overshoot_ok"] and out["contact_ok"]
    return out


# -- flying ---------------------------------------------------------------------------


def fly(
    controller: Controller, params: BlimpParams, seed: int, levels=PAPER_LEVELS_M,
    hold_s: float = PAPER_HOLD_S,
) -> ClosedLoopResult:  # fmt: skip
    """One run of a step schedule (the paper's by default), from rest at its first setpoint."""
    plant = Blimp(params, dt=controller.dt, seed=seed)
    return run_closed_loop(controller, plant, step_schedule(levels, hold_s, dt=controller.dt))


def fly_case(
    controller: Controller, case: Case | str, seed: int, *,
    levels: Sequence[float] = VALIDATION_LEVELS_M, hold_s: float = VALIDATION_HOLD_S,
    params_path: str | Path | None = None, h0: float | None = None,
) -> ClosedLoopResult:  # fmt: skip
    """One validation run of ``case`` (a :class:`Case` or a name in :data:`CASES`).

    The blimp starts at rest on the floor (``h0`` None) and takes off to the first
    setpoint, as a real flight does; starting in the air with the controller's memory
    empty would drop a heavy blimp onto the floor before any integral has built up.
    """
    case = CASES[case] if isinstance(case, str) else case
    params = case.params(params_path)
    plant = case.plant(params, controller.dt, seed)
    start = params.dynamics.floor_m if h0 is None else h0
    return run_closed_loop(controller, plant, step_schedule(levels, hold_s, dt=controller.dt),
                           h0=start)  # fmt: skip


def run_row(result: ClosedLoopResult, params: BlimpParams) -> dict[str, Any]:
    """The validation's figures of one run (true altitude), contact and its per-step metrics."""
    steps = result_metrics(result)
    c = contact(result.altitude, params.dynamics.floor_m, params.dynamics.ceiling_m,
                limit=result.plant_state.get("limit"))  # fmt: skip
    return {
        **schedule_figures(steps),
        "contact_ticks": c.ticks,
        "floor_ticks": c.floor_ticks,
        "ceiling_ticks": c.ceiling_ticks,
        "first_contact_s": c.first_contact_index * result.dt if c.touched else math.nan,
        "took_off": c.takeoff_index >= 0,
        "steps": [dataclasses.asdict(s) for s in steps],
    }


# Worker state: set before the pool forks, so factories and cases need not pickle.
_JOB: dict[str, Any] = {}


def _fly_job(job: tuple[str, str, int, bool]) -> dict[str, Any]:
    name, case_name, seed, keep = job
    case = _JOB["cases"][case_name]
    params = case.params(_JOB["params_path"])
    result = fly_case(
        _JOB["controllers"][name](), case, seed, levels=_JOB["levels"], hold_s=_JOB["hold_s"],
        params_path=_JOB["params_path"], h0=_JOB["h0"],
    )  # fmt: skip
    row = {"controller": name, "case": case_name, "seed": seed, **run_row(result, params)}
    if keep:
        row["trace"] = {"t": result.t, "reference": result.reference,
                        "altitude": result.altitude, "command": result.command}  # fmt: skip
    return row


def _mean(vals: Sequence[float]) -> float:
    vals = [float(v) for v in vals if not math.isnan(float(v))]
    return float(np.mean(vals)) if vals else math.nan


def _aggregate(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Seed means of one controller on one case, plus contact counts over the seeds."""
    out: dict[str, Any] = {f: _mean([r[f] for r in rows]) for f in SCHEDULE_FIGURES}
    worst = [r["settling_worst_s"] for r in rows if not math.isnan(r["settling_worst_s"])]
    out["settling_worst_s"] = max(worst, default=math.nan)
    out["unsettled_steps"] = int(sum(r["unsettled_steps"] for r in rows))
    out["steps_per_run"] = sum(1 for s in rows[0]["steps"] if s["direction"] != "hold")
    out["seeds"] = len(rows)
    out["contact_runs"] = sum(1 for r in rows if r["contact_ticks"] > 0)
    out["floor_ticks"] = _mean([r["floor_ticks"] for r in rows])
    out["ceiling_ticks"] = _mean([r["ceiling_ticks"] for r in rows])
    return out


@dataclass
class Validation:
    """Every run's figures, their seed means per controller and case, and the verdicts."""

    controllers: list[str]
    cases: list[Case]
    seeds: list[int]
    levels: list[float]
    hold_s: float
    runs: list[dict[str, Any]]
    """One row per (controller, case, seed): figures, contact, per-step metrics."""
    summary: dict[tuple[str, str], dict[str, Any]]
    """(controller, case) -> seed means, contact counts and ``judge``'s verdict."""
    traces: dict[tuple[str, str], list[dict[str, np.ndarray]]] = field(default_factory=dict)
    """(controller, case) -> per seed t, reference, altitude, command (kept cases only)."""
    reference_added: bool = False
    """True when the PID was flown only as the targets' reference."""

    def verdict(self, controller: str) -> dict[str, Any]:
        """Cases passed and failed (with the failed targets) by one controller."""
        failed = {}
        for case in self.cases:
            j = self.summary[(controller, case.name)]["judge"]
            bad = [t for t in ("ss", "overshoot", "contact") if not j[f"{t}_ok"]]
            if bad:
                failed[case.name] = bad
        return {"cases": len(self.cases), "passed": len(self.cases) - len(failed),
                "failed": failed, "pass": not failed}  # fmt: skip

    def table(self) -> str:
        """The readable report: method, figures per case and controller, verdict matrix."""
        return format_validation(self)

    def to_dict(self) -> dict[str, Any]:
        """Everything but the traces, JSON-ready (NaN as null)."""
        return jsonable({
            "schedule": {"levels_m": self.levels, "hold_s": self.hold_s},
            "seeds": self.seeds,
            "signal": "true altitude",
            "targets": {
                "default": {"ss_error_m": SS_TARGET_M, "ss_stretch_m": SS_STRETCH_M,
                            "max_overshoot": "<= PID's", "contact": "none"},
                "others": {"ss_error_m": f"<= max({SS_TARGET_M}, PID + {SS_MARGIN_M})",
                           "max_overshoot_m": f"<= {OVERSHOOT_FACTOR} PID + "
                                              f"{OVERSHOOT_MARGIN_M}",
                           "contact": "none"},
            },
            "controllers": self.controllers,
            "reference_added": self.reference_added,
            "cases": [{"name": c.name, "description": c.description, "buoyancy": c.buoyancy,
                       "unseen": c.unseen} for c in self.cases],
            "summary": [{"controller": n, "case": c, **s} for (n, c), s in self.summary.items()],
            "verdict": {n: self.verdict(n) for n in self.controllers},
            "runs": [{k: v for k, v in r.items() if k != "trace"} for r in self.runs],
        })  # fmt: skip

    def plot(self, path: Path) -> Path:
        """Paper Figs. 9/10: each controller beside the PID, seed runs thin, their mean thick."""
        return plot_validation(self, path)


def run_validation(
    controllers: dict[str, Callable[[], Controller]],
    *,
    cases: Sequence[str | Case] | None = None,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    levels: Sequence[float] = VALIDATION_LEVELS_M,
    hold_s: float = VALIDATION_HOLD_S,
    params_path: str | Path | None = None,
    processes: int = 2,
    trace_cases: Sequence[str] = ("default", "neutral"),
    h0: float | None = None,
) -> Validation:
    """Fly every controller (a factory of fresh controllers) on every case and seed; judge.

    ``cases`` are names in :data:`CASES` or :class:`Case` objects (default: all of
    :data:`CASES`). The PID is flown too if absent (the targets are relative to it).
    ``processes`` > 1 forks that many workers; each run is seeded, so the result is the
    same. Traces (for the plot) are kept for ``trace_cases`` only. Each run takes off
    from the floor (``h0`` None) unless ``h0`` gives a start altitude.
    """
    ctl = dict(controllers)
    added = "pid" not in ctl
    if added:
        from blimp_snn_core.controllers import build_controller

        ctl = {"pid": functools.partial(build_controller, "pid"), **ctl}
    chosen = [CASES[c] if isinstance(c, str) else c for c in (cases or list(CASES))]
    _JOB.update(controllers=ctl, cases={c.name: c for c in chosen}, levels=tuple(levels),
                hold_s=float(hold_s), params_path=params_path, h0=h0)  # fmt: skip
    jobs = [(n, c.name, int(s), c.name in trace_cases) for n in ctl for c in chosen for s in seeds]
    if processes > 1 and len(jobs) > 1 and "fork" in mp.get_all_start_methods():
        with mp.get_context("fork").Pool(min(processes, len(jobs))) as pool:
            rows = pool.map(_fly_job, jobs, chunksize=max(1, len(jobs) // (8 * processes)))
    else:
        rows = [_fly_job(j) for j in jobs]
    summary: dict[tuple[str, str], dict[str, Any]] = {}
    traces: dict[tuple[str, str], list[dict[str, np.ndarray]]] = {}
    for n in ctl:
        for c in chosen:
            rs = [r for r in rows if r["controller"] == n and r["case"] == c.name]
            summary[(n, c.name)] = _aggregate(rs)
            if c.name in trace_cases:
                traces[(n, c.name)] = [r["trace"] for r in rs]
    for (_, c), s in summary.items():
        s["judge"] = judge(s, summary[("pid", c)], default=c == "default")
    return Validation(controllers=list(ctl), cases=chosen, seeds=[int(s) for s in seeds],
                      levels=[float(v) for v in levels], hold_s=float(hold_s), runs=rows,
                      summary=summary, traces=traces, reference_added=added)  # fmt: skip


# -- reports --------------------------------------------------------------------------


def _cm(x: float, digits: int = 1) -> str:
    return "-" if math.isnan(x) else f"{100 * x:.{digits}f}"


def _s(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.1f}"


def _case_label(c: Case) -> str:
    return f"{c.name} [unseen]" if c.unseen else c.name


def format_validation(v: Validation) -> str:
    """Plain-text tables: the method, figures per case and controller, then pass/fail."""
    seeds = f"{len(v.seeds)} seeds ({v.seeds[0]}-{v.seeds[-1]})" if v.seeds else "no seeds"
    lines = [
        "Schedule " + " ".join(f"{h:g}" for h in v.levels) + f" m, each held {v.hold_s:g} s; "
        f"{seeds} per case; figures on the true altitude, mean over seeds.",
        f"Targets: default blimp ss <= {_cm(SS_TARGET_M, 0)} cm, max overshoot <= PID's, no "
        f"contact; every other case ss <= max({_cm(SS_TARGET_M, 0)} cm, PID + "
        f"{_cm(SS_MARGIN_M, 0)} cm), overshoot <= {OVERSHOOT_FACTOR:g} PID + "
        f"{_cm(OVERSHOOT_MARGIN_M, 0)} cm, no contact. [unseen]: no training run saw it.",
        "",
    ]
    w = max(len(_case_label(c)) for c in v.cases)
    wc = max(8, *(len(n) for n in v.controllers))
    head = (f"{'case':<{w}}  {'controller':<{wc}} {'ss cm':>6} {'worst':>6} {'up cm':>6} "
            f"{'down cm':>7} {'settle s':>8} {'unsettled':>9} {'contact':>7} "
            f"{'floor/ceil ticks':>16}  verdict")  # fmt: skip
    lines += [head, "-" * len(head)]
    for c in v.cases:
        for i, n in enumerate(v.controllers):
            s = v.summary[(n, c.name)]
            j = s["judge"]
            bad = [t for t in ("ss", "overshoot", "contact") if not j[f"{t}_ok"]]
            verdict = "pass" if not bad else "FAIL " + ",".join(bad)
            if n == "pid":
                verdict = "reference" if not bad else verdict
            label = _case_label(c) if i == 0 else ""
            lines.append(
                f"{label:<{w}}  {n:<{wc}} {_cm(s['ss_error_m']):>6} "
                f"{_cm(s['ss_error_worst_m']):>6} {_cm(s['overshoot_up_m']):>6} "
                f"{_cm(s['overshoot_down_m']):>7} {_s(s['settling_time_s']):>8} "
                f"{s['unsettled_steps']:>4}/{s['steps_per_run'] * s['seeds']:<4} "
                f"{s['contact_runs']:>3}/{s['seeds']:<3} "
                f"{s['floor_ticks']:>7.0f}/{s['ceiling_ticks']:<8.0f}  {verdict}"
            )
    lines += ["", "ss: mean over the holds of mean |ref - h| in each hold's last 10 s; worst: "
              "the worst hold; up/down: largest overshoot over the up / down steps; settle: "
              "mean time into the +-5 cm band (unsettled: steps never inside it at their "
              "end); contact: runs with floor or ceiling contact after take-off, and the mean "
              "ticks there.", ""]  # fmt: skip
    judged = [n for n in v.controllers if n != "pid"]
    if judged:
        wj = max(8, *(len(n) for n in judged))
        lines.append(f"{'pass/fail':<{w}}  " + " ".join(f"{n:>{wj}}" for n in judged))
        lines.append("-" * (w + 2 + (wj + 1) * len(judged)))
        for c in v.cases:
            cells = []
            for n in judged:
                j = v.summary[(n, c.name)]["judge"]
                bad = [k for k, t in (("ss", "ss"), ("os", "overshoot"), ("ct", "contact"))
                       if not j[f"{t}_ok"]]  # fmt: skip
                cells.append(f"{'pass' if not bad else ' '.join(bad):>{wj}}")
            lines.append(f"{_case_label(c):<{w}}  " + " ".join(cells))
        passed = [f"{v.verdict(n)['passed']}/{len(v.cases)}" for n in judged]
        lines.append(f"{'cases passed':<{w}}  " + " ".join(f"{p:>{wj}}" for p in passed))
        lines.append("(ss: steady-state error, os: overshoot, ct: contact; failed targets)")
    return "\n".join(lines)


def plot_validation(v: Validation, path: Path) -> Path:
    """One panel per controller and kept case: PID and controller, runs thin, mean thick."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kept = [c for c in v.cases if ("pid", c.name) in v.traces]
    others = [n for n in v.controllers if n != "pid"] or ["pid"]
    if not kept:
        raise ValueError("no traces kept: pass trace_cases to run_validation")
    fig, axes = plt.subplots(len(others), len(kept), figsize=(7.5 * len(kept), 2.8 * len(others)),
                             sharex=True, squeeze=False)  # fmt: skip
    for i, n in enumerate(others):
        for k, c in enumerate(kept):
            ax = axes[i][k]
            first = v.traces[("pid", c.name)][0]
            ax.plot(first["t"], first["reference"], "k--", lw=1, label="setpoint")
            for colour, name in (("C0", "pid"), ("C3", n)) if n != "pid" else (("C0", "pid"),):
                runs = v.traces[(name, c.name)]
                for r in runs:
                    ax.plot(r["t"], r["altitude"], colour, lw=0.5, alpha=0.35)
                mean = np.mean([r["altitude"] for r in runs], axis=0)
                ax.plot(first["t"], mean, colour, lw=1.8,
                        label=f"{name} (mean of {len(runs)})")  # fmt: skip
            ax.set_title(f"{n} vs PID, {_case_label(c)}", fontsize=9)
            ax.set_ylabel("altitude (m)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# -- the old per-run API (paper schedule), kept for the training report ----------------


def summary_row(result: ClosedLoopResult) -> dict[str, float]:
    """Up/down overshoot, rise time, steady-state error and oscillation of one run."""
    s = summarize(result_metrics(result))
    row = {}
    for group in ("up", "down", "steps"):
        for fig in FIGURES:
            row[f"{group}_{fig}"] = s.get(group, {}).get(fig, math.nan)
    return row


def validate(
    controllers: dict[str, Callable[[], Controller]],
    *,
    variants: list[str] | None = None,
    seeds: tuple[int, ...] = (0, 1, 2),
    params: BlimpParams | None = None,
) -> list[dict[str, Any]]:
    """One row of :func:`summary_row` figures per run of the paper's schedule on ``VARIANTS``.

    The older, lighter check (0.5 m steps only, no contact, no targets); the validation
    that judges controllers is :func:`run_validation`.
    """
    base = params if params is not None else load_blimp_params(buoyancy="negative")
    rows = []
    for name, make in controllers.items():
        for v in variants or list(VARIANTS):
            p = VARIANTS[v](base)
            for seed in seeds:
                rows.append({"controller": name, "variant": v, "seed": seed,
                             **summary_row(fly(make(), p, seed))})  # fmt: skip
    return rows


def default_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: each controller on the default blimp (mean over seeds), from :func:`validate`."""
    lines = [
        "| controller | overshoot up (cm) | overshoot down (cm) | rise time (s) | "
        "steady-state error (cm) | oscillation (+-cm) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name in dict.fromkeys(r["controller"] for r in rows):
        rs = [r for r in rows if r["controller"] == name and r["variant"] == "default"]

        def m(key: str, rs=rs) -> float:
            return _mean([r[key] for r in rs])

        lines.append(
            f"| {name} | {100 * m('up_overshoot_m'):.1f} | {100 * m('down_overshoot_m'):.1f} | "
            f"{m('steps_rise_time_s'):.1f} | {100 * m('steps_ss_error_m'):.1f} | "
            f"{100 * m('steps_oscillation_m'):.1f} |"
        )
    return "\n".join(lines)


def spread_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per controller, steady-state error and max overshoot on each variant."""
    names = list(dict.fromkeys(r["controller"] for r in rows))
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    head = "| variant | " + " | ".join(f"{n}: ss err / max overshoot (cm)" for n in names) + " |"
    lines = [head, "|---|" + "---:|" * len(names)]
    for v in variants:
        cells = []
        for n in names:
            rs = [r for r in rows if r["controller"] == n and r["variant"] == v]
            over = max(_mean([r["up_overshoot_m"] for r in rs]),
                       _mean([r["down_overshoot_m"] for r in rs]))  # fmt: skip
            ss = _mean([r["steps_ss_error_m"] for r in rs])
            cells.append(f"{100 * ss:.1f} / {100 * over:.1f}")
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_runs(results: dict[str, ClosedLoopResult], path: Path, title: str = "") -> Path:
    """Altitude of each controller on one blimp, setpoint dashed; command below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, axu) = plt.subplots(2, 1, figsize=(9, 6), sharex=True,
                                  gridspec_kw={"height_ratios": [2, 1]})  # fmt: skip
    first = next(iter(results.values()))
    ax.plot(first.t, first.reference, "k--", lw=1, label="setpoint")
    for i, (name, r) in enumerate(results.items()):
        ax.plot(r.t, r.altitude, f"C{i}", lw=1.2, label=name)
        axu.plot(r.t, r.command, f"C{i}", lw=0.7)
    ax.set_ylabel("altitude (m)")
    ax.legend(fontsize=8, ncol=3)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    axu.set_ylabel("command (V)")
    axu.set_xlabel("time (s)")
    axu.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- CLI ------------------------------------------------------------------------------

DEFAULT_MODES = "pid,pd,snn_pd,pd_snn_i,snn_full"


def add_validate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pd-file", default=None, help="PD net (default: the shipped one)")
    p.add_argument("--i-file", default=None, help="integral net (default: the shipped one)")
    p.add_argument("--modes", default=DEFAULT_MODES,
                   help=f"controllers, comma-separated (default {DEFAULT_MODES}; the PID is "
                        "always flown as the targets' reference)")  # fmt: skip
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        help=f"noise seeds per case, 0..N-1 (default 5; --quick {QUICK_SEEDS})",
    )
    p.add_argument(
        "--cases", default=None, help="comma-separated case names (default: all; see --list-cases)"
    )
    p.add_argument("--quick", action="store_true",
                   help=f"{QUICK_SEEDS} seeds on {len(QUICK_CASES)} cases (for tests)")  # fmt: skip
    p.add_argument("--default-only", action="store_true", help="only the default blimp")
    p.add_argument("--list-cases", action="store_true", help="print the cases and exit")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--json", type=Path, default=None, help="write every figure to this JSON")
    p.add_argument(
        "--plot",
        type=Path,
        default=None,
        help="PNG like paper Figs. 9/10 (default and neutral blimp)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="also write validation.md, validation.json and validation.png here",
    )
    p.add_argument("--strict", action="store_true",
                   help="exit 1 if a controller other than the PID misses a target")  # fmt: skip


def run_validate(args: argparse.Namespace) -> int:
    from blimp_snn_core.controllers import build_controller
    from blimp_snn_core.errors import ConfigError
    from blimp_snn_core.inputs import check_plot_path

    if args.list_cases:
        for c in CASES.values():
            print(f"{_case_label(c):<30} {c.description}")
        return 0
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    for m in modes:  # fail early, naming a bad mode or file
        build_controller(m, pd_file=args.pd_file, i_file=args.i_file)
    if args.default_only:
        cases = ["default"]
    elif args.cases:
        cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    else:
        cases = list(QUICK_CASES if args.quick else CASES)
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        raise ConfigError("validate", "cases", f"unknown case {unknown[0]!r}; have {list(CASES)}")
    for what, names in (("cases", cases), ("modes", modes)):
        twice = sorted({x for x in names if names.count(x) > 1})
        if twice:  # (`--cases default,default` flew it twice and counted "2/2" passed)
            raise ConfigError("validate", what, f"{twice[0]!r} is named twice")
    n_seeds = args.seeds if args.seeds is not None else (QUICK_SEEDS if args.quick else 5)
    if n_seeds < 1:
        raise ConfigError("validate", "seeds", "need at least 1")
    if args.jobs < 1:  # (0 and -1 ran serially without a word)
        raise ConfigError("validate", "jobs", f"need at least 1 worker, got {args.jobs}")
    check_plot_path("--plot", args.plot, make_folder=True)  # not after minutes of flights
    factories = {m: functools.partial(build_controller, m, pd_file=args.pd_file,
                                      i_file=args.i_file) for m in modes}  # fmt: skip
    v = run_validation(factories, cases=cases, seeds=tuple(range(n_seeds)),
                       processes=args.jobs)  # fmt: skip
    text = v.table()
    print(text)
    data = json.dumps(v.to_dict(), indent=1)
    written = []
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "validation.md").write_text("```\n" + text + "\n```\n")
        (args.out / "validation.json").write_text(data)
        written += [args.out / "validation.md", args.out / "validation.json",
                    v.plot(args.out / "validation.png")]  # fmt: skip
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(data)
        written.append(args.json)
    if args.plot is not None:
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        written.append(v.plot(args.plot))
    if written:
        print("wrote " + ", ".join(str(p) for p in written))
    if args.strict and not all(v.verdict(n)["pass"] for n in v.controllers if n != "pid"):
        return 1
    return 0
