"""Fly controllers on blimps outside `blimp-snn validate`'s cases: 1.4 m steps (0.4 <->
1.8 m, 60 s holds) on variations beyond the training range, a check that no training run
and no validation case saw. docs/training.md's "Beyond the validation" quotes it (and
says where it was used to choose between candidates).

    NUMBA_NUM_THREADS=1 .venv/bin/python docs/probe_beyond.py \
        --pair "run 44=PD.json,I.json" --pair "pd_snn_i=,I.json" [--seeds 3]

A pair with an empty PD file flies ``pd_snn_i`` (the classic PD beside the net); the PID
is always flown as the reference.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from multiprocessing import Pool

import numpy as np

from blimp_snn_core import evaluation as ev
from blimp_snn_core.controllers import build_controller
from blimp_snn_core.evaluation import _act, _dyn, _lid  # the cases' own helpers
from blimp_snn_core.plants.params import BlimpParams

LEVELS_M = (0.4, 1.8, 0.4, 1.8, 0.4)
HOLD_S = 60.0


_CHANGES: dict[str, Callable[[BlimpParams], BlimpParams]] = {
    "default": lambda p: p,
    "thrust -30%": lambda p: _act(p, thrust_max_n=0.7 * p.actuator.thrust_max_n),
    "thrust +30%": lambda p: _act(p, thrust_max_n=1.3 * p.actuator.thrust_max_n),
    "deadzone 0.2 V": lambda p: _act(p, deadzone_v=0.2),
    "servo 1.5 s": lambda p: _act(p, servo_reversal_time_s=1.5),
    "air currents x3": lambda p: _dyn(p, air_current_sigma_n=3 * p.dynamics.air_current_sigma_n),
    "mass x2": lambda p: _dyn(p, mass_kg=2 * p.dynamics.mass_kg,
                              added_mass_kg=2 * p.dynamics.added_mass_kg),
    "buoyancy -15 g": lambda p: _dyn(p, net_buoyancy_g=-15.0),
    "buoyancy +3 g": lambda p: _dyn(p, net_buoyancy_g=3.0),
    "lidar noise 5 cm": lambda p: _lid(p, noise_sigma_m=0.05),
    "sensor delay +3": lambda p: _lid(p, delay_samples=p.lidar.delay_samples + 3),
}  # fmt: skip
PROBES: dict[str, ev.Case] = {
    name: ev.Case(name, name, change=change, unseen=True) for name, change in _CHANGES.items()
}
"""Beyond the training randomisation (buoyancy -10..+5 g, mass and drag +-30 %, servo
0.3-1.0 s, lidar noise to 3 cm, delay +1) and beyond validate's unseen cases."""


def _fly(job: tuple[str, str, str, str, int]) -> tuple[str, str, dict]:
    label, pd, i, probe, seed = job
    if label == "pid":
        c = build_controller("pid")
    elif pd:
        c = build_controller("snn_full", pd_file=pd, i_file=i)
    else:
        c = build_controller("pd_snn_i", i_file=i)
    case = PROBES[probe]
    res = ev.fly_case(c, case, seed, levels=LEVELS_M, hold_s=HOLD_S)  # from the floor
    return label, probe, ev.run_row(res, case.params())


def probe_table(pairs: dict[str, tuple[str, str]], seeds: int = 3, jobs: int = 2) -> str:
    """The markdown table: each probe's steady state, largest overshoot and contact runs
    for the PID and each ``label: (pd_file, i_file)`` (pd_file "" flies pd_snn_i)."""
    pairs = {"pid": ("", ""), **pairs}
    work = [(lb, pd, i, pr, s) for lb, (pd, i) in pairs.items() for pr in PROBES
            for s in range(seeds)]  # fmt: skip
    with Pool(jobs) as pool:
        rows = pool.map(_fly, work)
    table: dict[tuple[str, str], list[dict]] = {}
    for label, probe, row in rows:
        table.setdefault((label, probe), []).append(row)

    def mean(rs: list[dict], k: str) -> float:
        return float(np.mean([r[k] for r in rs]))

    lines = [f"1.4 m steps ({', '.join(f'{x:g}' for x in LEVELS_M)} m), {HOLD_S:g} s holds, "
             f"{seeds} seeds; cells: steady state cm / largest overshoot cm / runs with "
             "contact.", "", "| probe | " + " | ".join(pairs) + " |",
             "|---|" + "---|" * len(pairs)]  # fmt: skip
    for probe in PROBES:
        cells = []
        for label in pairs:
            rs = table[(label, probe)]
            cells.append(f"{100 * mean(rs, 'ss_error_m'):.1f} / "
                         f"{100 * mean(rs, 'max_overshoot_m'):.0f} / "
                         f"{sum(r['contact_ticks'] > 0 for r in rs)}")  # fmt: skip
        lines.append(f"| {probe} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def parse_pairs(argv: list[str] | None, description: str) -> tuple[dict, int, int]:
    """``--pair "label=PD.json,I.json"`` (repeated), ``--seeds``, ``--jobs``: the pairs,
    seeds and jobs (shared with docs/probe_edges.py)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--pair", action="append", default=[], help='"label=PD.json,I.json"')
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    pairs = {}
    for text in a.pair:
        label, files = text.split("=", 1)
        pd, i = files.split(",", 1)
        pairs[label] = (pd, i)
    return pairs, a.seeds, a.jobs


def main(argv: list[str] | None = None) -> int:
    print(probe_table(*parse_pairs(argv, __doc__.splitlines()[0])))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
