"""Closed-loop flight throughput: individual-ticks/s of the batched simulator.

One individual-tick is one controller flying one blimp for one 0.1 s control tick (SNN
step(s), sequencer, rotor, ten dynamics substeps, lidar), so the figure compares with
the open-loop individual-steps/s of ``population.py``. Setup as closed-loop evolution
would use it: P individuals x K blimps (randomised buoyancy, mass, drag, servo time,
lidar noise and delay) on random 0.3-1.0 m step schedules, features only (no traces).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numba
import numpy as np

from blimp_snn_core.controllers import default_file
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import REFERENCE_GAINS
from blimp_snn_core.plants.params import default_blimp_params
from blimp_snn_core.population.flight import fly, prepare_flights
from blimp_snn_core.schedule import random_schedule
from blimp_snn_core.spec import HIDDEN_TYPES, NetSpec


def _median_time(fn, repeats: int, clock=time.perf_counter) -> float:
    fn()  # warm-up (and numba compilation)
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return float(np.median(times))


def _rates(fn, jobs: int, repeats: int) -> tuple[float, float]:
    """Wall-clock rate on all threads, and CPU-time rate on one thread (per core).

    The per-core figure moves little when other processes share the machine (the wall
    figure then drops with the CPU share this process gets); twice it is what two idle
    cores give, as the jobs are independent.
    """
    wall = jobs / _median_time(fn, repeats)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        core = jobs / _median_time(fn, repeats, time.process_time)
    finally:
        numba.set_num_threads(threads)
    return wall, core


def _blimps(k: int, rng: np.random.Generator) -> list:
    """K blimps around the shipped one, spread like the brief's variations."""
    p = default_blimp_params()
    out = []
    for _ in range(k):
        a, d, li = p.actuator, p.dynamics, p.lidar
        out.append(
            replace(
                p,
                actuator=replace(a, servo_reversal_time_s=float(rng.uniform(0.3, 1.0))),
                dynamics=replace(
                    d,
                    net_buoyancy_g=float(rng.uniform(-10, 5)),
                    mass_kg=d.mass_kg * float(rng.uniform(0.7, 1.3)),
                    drag_quadratic_n_per_mps2=d.drag_quadratic_n_per_mps2
                    * float(rng.uniform(0.7, 1.3)),
                ),
                lidar=replace(
                    li,
                    noise_sigma_m=float(rng.uniform(0.01, 0.03)),
                    delay_samples=int(rng.integers(0, 2)),
                ),
            )
        )
    return out


def bench(pop: int = 50, blimps: int = 8, ticks: int = 3000, repeats: int = 5) -> list[dict]:
    rng = np.random.default_rng(0)
    flights = prepare_flights(
        _blimps(blimps, rng),
        list(range(blimps)),
        [random_schedule(ticks * 0.1, seed=k) for k in range(blimps)],
    )
    cases: list[tuple[str, str, dict]] = []
    for hidden in HIDDEN_TYPES:
        spec = NetSpec.for_net("pd", hidden)
        cases.append((f"snn_pd {hidden}", hidden, {"pd": (spec, spec.random(rng, pop))}))
    pd_spec, i_spec = NetSpec.for_net("pd", "riwta"), NetSpec.for_net("i", "iwta")
    full = {"pd": (pd_spec, pd_spec.random(rng, pop)), "i": (i_spec, i_spec.random(rng, pop))}
    cases.append(("snn_full riwta+iwta", "", full))
    shipped = default_file("pd"), default_file("i")
    if all(f.exists() for f in shipped):
        pd_cf, i_cf = (ControllerFile.load(f) for f in shipped)
        nets = {
            "pd": (pd_cf.spec, np.repeat(pd_cf.values[None], pop, 0)),
            "i": (i_cf.spec, np.repeat(i_cf.values[None], pop, 0)),
        }
        cases.append(("snn_full shipped", "", nets))
    cases.append(("pid (plant only)", "", {"gains": [REFERENCE_GAINS] * pop}))
    rows = []
    jobs = pop * blimps * ticks
    for label, hidden, kw in cases:
        mode = label.split()[0]
        wall, core = _rates(lambda m=mode, k=kw: fly(m, flights, record=False, **k), jobs, repeats)
        rows.append({"case": label, "hidden": hidden, "rate": wall, "core": core})
    return rows


def report(
    rows: list[dict], pop: int, blimps: int, ticks: int, open_loop: dict[str, float] | None = None
) -> str:
    """The table; ``open_loop`` maps a hidden type to the open-loop numba figure (same run)."""
    open_loop = open_loop or {}
    lines = [
        f"Closed-loop flights, P = {pop}, K = {blimps} blimps, T = {ticks} ticks, float64, "
        f"{numba.get_num_threads()} threads; million individual-ticks/s (median)",
        f"{'case':<22}{'closed':>9}{'per core':>10}{'open loop':>11}",
    ]
    for r in rows:
        ol = open_loop.get(r["hidden"])
        ol_s = f"{ol / 1e6:>11.2f}" if ol else f"{'':>11}"
        lines.append(f"{r['case']:<22}{r['rate'] / 1e6:>9.2f}{r['core'] / 1e6:>10.2f}{ol_s}")
    lines.append(
        "closed: wall clock, all threads; per core: CPU time on one thread (less load-sensitive; "
        "x2 = two idle cores).\nopen loop: population.py's numba figure for the same PD "
        "net (pair), this run; closed loop adds the blimp (sequencer, rotor, 10 substeps, "
        "lidar) per tick."
    )
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(bench(), 50, 8, 3000))
