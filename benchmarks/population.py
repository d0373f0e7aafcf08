"""Population simulator throughput: individual-steps/s per hidden type and backend.

Baseline, measured in the same run: a per-individual loop in torch (one network at a
time, the way SNN libraries are usually driven), on the same parameters and inputs.
"""

from __future__ import annotations

import time

import numpy as np

from blimp_snn_core.population import simulate, torch_backend
from blimp_snn_core.spec import HIDDEN_TYPES, NetSpec, dense


def _median_time(fn, repeats: int) -> float:
    fn()  # warm-up (and numba compilation)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench(
    pop: int = 50, steps: int = 1150, baseline_steps: int = 115, repeats: int = 5,
    connectivities: tuple[str, ...] = ("pair", "full"),
) -> list[dict]:  # fmt: skip
    rng = np.random.default_rng(0)
    errors = np.cumsum(rng.normal(0, 0.02, (1, steps)), axis=1)
    rows = []
    for connectivity in connectivities:
        for hidden in HIDDEN_TYPES:
            spec = NetSpec.for_net("pd", hidden, connectivity)
            values = spec.random(rng, pop)
            row = {"net": f"{hidden}/{connectivity}", "genes": spec.size}
            for backend in ("numba", "torch"):
                t = _median_time(
                    lambda b=backend, s=spec, v=values: simulate(s, v, errors, backend=b),
                    repeats,
                )
                row[backend] = pop * steps / t
            d = dense(spec, spec.unflatten(values))
            short = errors[:, :baseline_steps]
            t = _median_time(
                lambda d=d, s=spec, e=short: torch_backend.simulate(
                    d, s.recurrent, s.adaptive, e, naive=True
                ),
                max(1, repeats // 2),
            )
            row["baseline"] = pop * baseline_steps / t
            rows.append(row)
    return rows


def report(rows: list[dict], pop: int, steps: int) -> str:
    lines = [
        f"Population simulator, P = {pop}, B = 1, T = {steps}, float64; "
        "million individual-steps/s (median)",
        f"{'net':<14}{'genes':>7}{'numba':>9}{'torch':>9}{'baseline':>10}"
        f"{'numba/base':>12}{'torch/base':>12}",
    ]
    for r in rows:
        lines.append(
            f"{r['net']:<14}{r['genes']:>7}{r['numba'] / 1e6:>9.2f}{r['torch'] / 1e6:>9.2f}"
            f"{r['baseline'] / 1e6:>10.3f}{r['numba'] / r['baseline']:>11.0f}x"
            f"{r['torch'] / r['baseline']:>11.0f}x"
        )
    lines.append("baseline: torch, one individual at a time (per-individual loop).")
    return "\n".join(lines)
