"""Training throughput: generations/s for PD-LIF and I-IWTA-LIF, split into simulation
and CMA-ES update, beside baselines measured in the same run (stock EvoTorch CMAES for
the update, the per-individual torch loop for the simulation).

Run: `.venv/bin/python benchmarks/training.py [--generations 300]`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from blimp_snn_core import dataset as D
from blimp_snn_core.population import torch_backend
from blimp_snn_core.spec import dense
from blimp_snn_core.training import cmaes
from blimp_snn_core.training.trainer import TrainConfig, Trainer


def time_training(net: str, hidden: str, generations: int, stock: bool = False) -> dict:
    import tempfile

    data = D.build(net, count=8, seed=0)
    cfg = TrainConfig(net=net, hidden=hidden, generations=generations, seed=0,
                      test_every=50, checkpoint_every=10**9)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        if stock:  # the unmodified EvoTorch update, same everything else
            saved = cmaes.FullCMAES.update_C
            cmaes.FullCMAES.update_C = cmaes.CMAES.update_C
        try:
            tr = Trainer(cfg, data, tmp)
        finally:
            if stock:
                cmaes.FullCMAES.update_C = saved
        if stock:
            tr.searcher.update_C = cmaes.CMAES.update_C.__get__(tr.searcher)
        sim = [0.0]
        inner = tr._fitness

        def timed(genes):
            t0 = time.perf_counter()
            out = inner(genes)
            sim[0] += time.perf_counter() - t0
            return out

        tr.searcher.problem._objective_func = lambda x: _as_tensor(timed(x.numpy()), x)
        for _ in range(5):  # warm-up (numba compile, caches)
            tr.step()
        sim[0] = 0.0
        t0 = time.perf_counter()
        n = generations - 5
        for _ in range(n):
            tr.step()
        total = time.perf_counter() - t0
    per = total / n
    return {"net": f"{net.upper()}-{hidden}", "dim": tr.spec.size, "separable": tr.separable,
            "gen_per_s": 1 / per, "sim_ms": 1e3 * sim[0] / n,
            "update_ms": 1e3 * (total - sim[0]) / n}  # fmt: skip


def _as_tensor(values, like):
    import torch

    return torch.as_tensor(values, dtype=like.dtype)


def naive_sim_ms(net: str, hidden: str) -> float:
    """One generation's simulation with the per-individual torch loop (short run, scaled)."""
    cfg = TrainConfig(net=net, hidden=hidden)
    spec = cfg.spec()
    rng = np.random.default_rng(0)
    d = dense(spec, spec.unflatten(spec.random(rng, 50)))
    steps = 115
    err = rng.normal(0, 0.3, (1, steps))
    t0 = time.perf_counter()
    torch_backend.simulate(d, spec.recurrent, spec.adaptive, err, naive=True)
    full_len = 1150 if net == "pd" else 2500
    return 1e3 * (time.perf_counter() - t0) * full_len / steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--generations", type=int, default=300)
    args = ap.parse_args(argv)
    rows = [time_training("pd", "lif", args.generations),
            time_training("i", "iwta", args.generations)]  # fmt: skip
    stock = time_training("pd", "lif", max(30, args.generations // 5), stock=True)
    print("Training, population 50, float64, numba backend (medians not needed: long loops)")
    print(f"{'net':<12}{'genes':>7}{'cov':>6}{'gen/s':>8}{'sim ms':>8}{'cma ms':>8}"
          f"{'naive sim ms':>14}{'50k gens':>10}")  # fmt: skip
    for r in rows:
        naive = naive_sim_ms(*r["net"].lower().split("-"))
        print(
            f"{r['net']:<12}{r['dim']:>7}{'sep' if r['separable'] else 'full':>6}"
            f"{r['gen_per_s']:>8.1f}{r['sim_ms']:>8.2f}{r['update_ms']:>8.2f}"
            f"{naive:>14.0f}{50000 / r['gen_per_s'] / 60:>8.1f} min"
        )
    print(f"baseline update: stock EvoTorch CMAES on PD-lif, {stock['update_ms']:.2f} ms/gen "
          f"(ours {rows[0]['update_ms']:.2f}: {stock['update_ms'] / rows[0]['update_ms']:.1f}x)")
    print("naive sim: per-individual torch loop, one generation (50 individuals), same lengths.")
    print("target: 50,000 PD-LIF generations in <= 60 min on 2 cores.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
