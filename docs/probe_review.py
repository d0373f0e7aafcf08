"""The shipped controllers on the flights a read-only review (2026-12-17, sixteenth
session) found hard for ``snn_full``: 0.2 m steps, blimps heavier than the validation's
-10 g, a long descent from near the ceiling, and a slow motor on a 10-minute hold. None
of these flights chose anything: they were measured after the nets were shipped, and
README.md's "Where the results stand" quotes them as the weak spots they are.

    NUMBA_NUM_THREADS=1 .venv/bin/python docs/probe_review.py [--seeds 3] [--jobs 2]

Contact is counted between ticks (``metrics.contact`` with the plant's per-period limit
flag). Every flight starts at rest on the floor unless it says otherwise.
"""

from __future__ import annotations

import argparse
from multiprocessing import Pool

import numpy as np

from blimp_snn_core import evaluation as ev
from blimp_snn_core.closed_loop import run_closed_loop
from blimp_snn_core.controllers import build_controller
from blimp_snn_core.evaluation import _act, _dyn
from blimp_snn_core.metrics import contact, result_metrics
from blimp_snn_core.plants import Blimp, default_blimp_params
from blimp_snn_core.schedule import step_schedule

MODES = ("pid", "pd_snn_i", "snn_full")


def _flight(params, levels, hold_s, mode, seed, h0=None):
    res = run_closed_loop(build_controller(mode), Blimp(params, dt=0.1, seed=seed),
                          step_schedule(levels, hold_s, dt=0.1),
                          h0=params.dynamics.floor_m if h0 is None else h0)  # fmt: skip
    d = params.dynamics
    c = contact(res.altitude, d.floor_m, d.ceiling_m, limit=res.plant_state["limit"])
    return res, c


def _small(job):
    base, d, mode, seed = job
    res, _ = _flight(default_blimp_params(), [base, base + d, base], 60.0, mode, seed)
    return ("small", f"{base:g} -> {base + d:g} m", mode), 100 * result_metrics(res)[1].overshoot_m


def _heavy(job):
    grams, mode, seed = job
    p = _dyn(default_blimp_params(), net_buoyancy_g=grams)
    res, c = _flight(p, list(ev.VALIDATION_LEVELS_M), ev.VALIDATION_HOLD_S, mode, seed)
    steps = result_metrics(res)
    down = next(s for s in steps if s.start_m == 1.5 and s.target_m == 0.5)
    k0 = round(down.t_start_s / 0.1)
    k1 = k0 + round(ev.VALIDATION_HOLD_S / 0.1)
    low = 100 * float(np.min(res.altitude[k0:k1]))
    return ("heavy", f"{grams:g} g", mode), (low, c.ticks > 0)


def _ceiling(job):
    mode, seed = job
    res, c = _flight(default_blimp_params(), [1.0, 0.5], 70.0, mode, seed, h0=2.9)
    return ("ceiling", "from rest at 2.9 m: 1.0, 0.5 m", mode), (
        100 * float(np.min(res.altitude)), c.ticks > 0)


def _slow_motor(job):
    tau, mode, seed = job
    p = _act(default_blimp_params(), motor_time_constant_s=tau)
    res, _ = _flight(p, [1.0], 600.0, mode, seed)
    tail = res.altitude[-3000:]  # (the last 300 s)
    return ("motor", f"motor lag {tau:g} s", mode), (
        100 * float(np.mean(np.abs(1.0 - tail))), 100 * float(np.ptp(tail)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    seeds = range(a.seeds)
    with Pool(a.jobs) as pool:
        small = pool.map(_small, [(b, d, m, s) for b in (0.5, 1.0) for d in (0.2, -0.2)
                                  for m in MODES for s in seeds])  # fmt: skip
        heavy = pool.map(_heavy, [(g, m, s) for g in (-12.0, -15.0, -20.0) for m in MODES
                                  for s in seeds])  # fmt: skip
        ceiling = pool.map(_ceiling, [(m, s) for m in MODES for s in seeds])
        motor = pool.map(_slow_motor, [(t, m, s) for t in (0.6, 0.75) for m in MODES
                                       for s in seeds[:2]])  # fmt: skip

    def lows(runs) -> str:
        return (" / ".join(f"{lo:.1f}" for lo, _ in runs)
                + f"; contact {sum(t for _, t in runs)}/{len(runs)}")  # fmt: skip

    def rows(results):
        out: dict[tuple, list] = {}
        for key, value in results:
            out.setdefault(key[:2], {}).setdefault(key[2], []).append(value)
        return out

    print(f"Seeds 0-{a.seeds - 1}; cells per controller.\n")
    print("**0.2 m steps** (60 s holds from the floor): overshoot of the step, cm, mean (max)\n")
    print("| step | " + " | ".join(MODES) + " |\n|---|" + "---|" * len(MODES))
    for (_, label), by in rows(small).items():
        print(f"| {label} | " + " | ".join(
            f"{np.mean(by[m]):.1f} ({max(by[m]):.1f})" for m in MODES) + " |")
    print("\n**Heavier blimps** (validation schedule): lowest altitude on the 1.5 -> 0.5 m "
          "down-step, cm, per seed; runs with contact anywhere after take-off\n")
    print("| buoyancy | " + " | ".join(MODES) + " |\n|---|" + "---|" * len(MODES))
    for (_, label), by in rows(heavy).items():
        print(f"| {label} | " + " | ".join(lows(by[m]) for m in MODES) + " |")
    print("\n**A descent from near the ceiling**: lowest altitude, cm, per seed; contact runs\n")
    print("| flight | " + " | ".join(MODES) + " |\n|---|" + "---|" * len(MODES))
    for (_, label), by in rows(ceiling).items():
        print(f"| {label} | " + " | ".join(lows(by[m]) for m in MODES) + " |")
    print("\n**A slow motor**, 1.0 m held 600 s: over the last 300 s, mean |e| cm / "
          "peak-to-peak cm, per seed\n")
    print("| motor | " + " | ".join(MODES) + " |\n|---|" + "---|" * len(MODES))
    for (_, label), by in rows(motor).items():
        print(f"| {label} | " + " | ".join(
            " / ".join(f"{e:.1f}, {pp:.0f}" for e, pp in by[m]) for m in MODES) + " |")


if __name__ == "__main__":
    main()
