"""Fly controllers on the edges a user meets that `blimp-snn validate` does not fly: small
steps, large steps both ways, heavy take-offs, long holds on the floor, and 3-4 ticks of
loop latency on a long hold. docs/training.md ("Edges beyond the validation") quotes it.

    NUMBA_NUM_THREADS=1 .venv/bin/python docs/probe_edges.py \
        --pair "run 65=params/snn_full_pd_lif.json,params/snn_full_i_rlif.json" [--seeds 3]

Why a script of its own: the ninth session's review found these weak spots with one-off
scripts that were not kept; this makes the figures reproducible and lets a candidate pair
be read against the shipped one on the same seeds. The PID is always flown as the
reference. Every flight starts at rest on the floor, as `validate`'s do.
"""

from __future__ import annotations

from dataclasses import dataclass
from multiprocessing import Pool

import numpy as np
from probe_beyond import parse_pairs  # docs/, beside this script

from blimp_snn_core import evaluation as ev
from blimp_snn_core.controllers import build_controller
from blimp_snn_core.evaluation import _dyn, _lid  # the cases' own helpers
from blimp_snn_core.metrics import contact


@dataclass(frozen=True)
class Edge:
    """One probe: a validate-style case flown on its own schedule."""

    case: ev.Case
    levels: tuple[float, ...]
    hold_s: float
    tail_s: float = 0.0
    """> 0: also report the peak-to-peak altitude over the flight's last ``tail_s``."""


def _held(s: float) -> ev.Case:
    return ev.Case(f"held {s:g} s", f"held down by {ev.HELD_G:g} gf for {s:g} s",
                   disturbance=ev.Hold(delta_g=-ev.HELD_G, end_s=s), unseen=True)


def _delay(extra: int) -> ev.Case:
    return ev.Case(f"delay +{extra}", f"{extra} extra samples of lidar delay", unseen=True,
                   change=lambda p: _lid(p, delay_samples=p.lidar.delay_samples + extra))


def _heavy(g: float) -> ev.Case:
    return ev.Case(f"buoyancy {g:g} g", f"net buoyancy {g:g} gf", unseen=True,
                   change=lambda p: _dyn(p, net_buoyancy_g=g))


EDGES: dict[str, Edge] = {
    "steps 0.1-0.25 m": Edge(ev.CASES["default"], (0.5, 0.6, 0.5, 0.75, 0.5, 0.6), 40.0),
    "steps 1.7 m both ways": Edge(ev.CASES["default"], (0.3, 2.0, 0.3, 2.0, 0.3), 60.0),
    "take-off, -16 g": Edge(_heavy(-16.0), (0.5, 1.0, 0.5), 60.0),
    "take-off, -19 g": Edge(_heavy(-19.0), (0.5, 1.0, 0.5), 60.0),
    "held 45 s": Edge(_held(45.0), (1.0, 0.5), 105.0),
    "held 300 s": Edge(_held(300.0), (1.0, 0.5), 360.0),
    "delay +2, 10 min": Edge(_delay(2), (1.0,), 600.0, tail_s=300.0),
    "delay +3, 10 min": Edge(_delay(3), (1.0,), 600.0, tail_s=300.0),
}
"""Small and large steps on the default blimp; heavy blimps beyond the training range
(-10..+5 g); long holds on the floor (the integral reaches its clamp after ~45 s); with the
shipped lidar's one sample, delay +2 and +3 are 3 and 4 ticks of latency in all."""


def _fly(job: tuple[str, str, str, str, int]) -> tuple[str, str, dict]:
    label, pd, i, name, seed = job
    c = build_controller("pid") if label == "pid" else build_controller(
        "snn_full", pd_file=pd, i_file=i)  # fmt: skip
    e = EDGES[name]
    params = e.case.params()
    res = ev.fly_case(c, e.case, seed, levels=e.levels, hold_s=e.hold_s)
    row = ev.run_row(res, params)
    ct = contact(res.altitude, params.dynamics.floor_m, params.dynamics.ceiling_m,
                 limit=res.plant_state.get("limit"))  # fmt: skip
    row["floor_ticks"] = ct.floor_ticks
    if e.tail_s:
        tail = res.altitude[-round(e.tail_s / res.dt):]
        row["p2p_m"] = float(tail.max() - tail.min())
    return label, name, row


def edge_table(pairs: dict[str, tuple[str, str]], seeds: int = 3, jobs: int = 2) -> str:
    """The markdown table for the PID and each ``label: (pd_file, i_file)``."""
    pairs = {"pid": ("", ""), **pairs}
    work = [(lb, pd, i, n, s) for lb, (pd, i) in pairs.items() for n in EDGES
            for s in range(seeds)]  # fmt: skip
    with Pool(jobs) as pool:
        rows = pool.map(_fly, work)
    table: dict[tuple[str, str], list[dict]] = {}
    for label, name, row in rows:
        table.setdefault((label, name), []).append(row)

    def mean(rs: list[dict], k: str) -> float:
        return float(np.mean([r[k] for r in rs]))

    lines = [f"{seeds} seeds, from the floor; cells: steady state cm / largest overshoot cm / "
             "runs with contact after take-off (mean floor ticks); the 10 min holds add the "
             "peak-to-peak altitude over their last 5 min, cm.", "",
             "| edge | " + " | ".join(pairs) + " |", "|---|" + "---|" * len(pairs)]
    for name in EDGES:
        cells = []
        for label in pairs:
            rs = table[(label, name)]
            cell = (f"{100 * mean(rs, 'ss_error_m'):.1f} / {100 * mean(rs, 'max_overshoot_m'):.0f}"
                    f" / {sum(r['contact_ticks'] > 0 for r in rs)}")
            if any(r["contact_ticks"] > 0 for r in rs):
                cell += f" ({mean(rs, 'floor_ticks'):.0f})"
            if "p2p_m" in rs[0]:
                cell += f" / p-p {100 * mean(rs, 'p2p_m'):.0f}"
            cells.append(cell)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    print(edge_table(*parse_pairs(argv, __doc__.splitlines()[0])))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
