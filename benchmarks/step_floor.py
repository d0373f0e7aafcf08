"""What a PD-LIF generation could cost here: the real trainer against two skeletons.

Why: the issue asks for 250 generations/s (4 ms a generation) and a 2 ms CMA-ES step; the
trainer measures ~4.5-5 ms. This script shows where the floor is, in one run, rounds
interleaved:

* ``trainer``: ``Trainer.step`` (P = 50, T = 1150, the crew, the prefetched draw);
* ``compiled``: the same with the compiled CMA-ES step (``cma_step="compiled"``);
* ``big ops``: the real fitness, and around it only the step's big operations on the
  trainer's own tensors: normal draw, ``A z``, ``m + sigma y``, argsort, rank-mu product,
  the compiled C update, Cholesky. A CMA-ES step made of a few compiled calls would cost
  about this;
* ``+ small ops``: the same plus the ~20 small torch operations a step must keep to give
  EvoTorch's results bit for bit (``topk``, the weighted recombination sums, the norms,
  ``exp``, ``pow``, ``where``: torch's reductions and transcendentals, whose rounding a
  compiled loop would not reproduce).

The skeletons do not update the distribution (the same m, C, A every generation): they
time operations, not an optimiser. Figures: docs/benchmarks.md ("Where a PD-LIF
generation's time goes"). Run: `.venv/bin/python benchmarks/step_floor.py [--rounds 8]`.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time

import numpy as np
import torch

from blimp_snn_core import dataset as D
from blimp_snn_core.training.cmaes import _fused_c_update
from blimp_snn_core.training.trainer import TrainConfig, Trainer


def _skeleton(tr: Trainer, small_ops: bool, draw: bool = True):
    """One generation's big operations (and, with ``small_ops``, the small ones a
    bit-identical step keeps) on the trainer's tensors; returns a callable. ``draw``
    False: the normal numbers drawn once beforehand (the draw off the critical path, as
    the prefetch puts it on the second core)."""
    s = tr.searcher
    d, n = s.problem.solution_length, s.popsize
    C, A, m, sigma = s.C.clone(), s.A.clone(), s.m.clone(), s.sigma.clone()
    w, mu = s.weights.clone(), int(s.mu)
    keep = int((w > 0).sum())
    gen = torch.Generator().manual_seed(0)
    kernel = _fused_c_update()
    rmu, out = torch.empty_like(C), torch.empty_like(C)
    wpc = torch.zeros(d, dtype=C.dtype)
    drawn = None if draw else torch.empty((n, d), dtype=C.dtype).normal_(generator=gen)

    def one() -> None:
        zs = torch.empty((n, d), dtype=C.dtype).normal_(generator=gen) if draw else drawn
        ys = (A @ zs.T).T
        xs = m.unsqueeze(0) + sigma * ys
        f = torch.as_tensor(tr._fitness(xs.numpy()))
        ranks = torch.argsort(torch.argsort(f))
        wts = w[ranks]
        if small_ops:
            top = torch.topk(wts, k=mu)
            local = torch.sum(top.values.unsqueeze(-1) * zs[top.indices], dim=0)
            torch.sum(top.values.unsqueeze(-1) * ys[top.indices], dim=0)
            norm = torch.norm(local)
            torch.exp(0.01 * (norm / 19.0 - 1))
            sq = norm.pow(2.0) / (1 - (1 - torch.tensor(0.1, dtype=C.dtype)) ** 9)
            ((sq / d) - 1 < 1.01).any().to(C.dtype)
            aw = torch.where(wts > 0, wts, d * wts / torch.norm(zs, dim=-1).pow(2.0))
            torch.tensor(0.5, dtype=C.dtype) ** 0.5
            torch.matmul(ys.T * aw, ys, out=rmu)
        elif s.active:  # (active CMA: every sample has a weight, as in the real step)
            yk = ys[torch.argsort(f)]
            torch.matmul(yk.T * w, yk, out=rmu)
        else:
            yk = ys[torch.argsort(f)[:keep]]
            torch.matmul(yk.T * w[:keep], yk, out=rmu)
        if kernel is not None:
            kernel(C.numpy(), rmu.numpy(), wpc.numpy(), 1e-5, 1e-4, 1.0, out.numpy())
        else:  # pragma: no cover - without numba
            torch.add(C, rmu, out=out)
        torch.linalg.cholesky(C)

    return one


def bench(rounds: int = 8, per_round: int = 100) -> dict[str, float]:
    """Median ms a generation of the trainer and both skeletons, rounds interleaved."""
    data = D.build("pd", count=8, seed=0)
    cfg = TrainConfig(net="pd", hidden="lif", generations=10**9, seed=0,
                      test_every=10**9, checkpoint_every=10**9)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp, tempfile.TemporaryDirectory() as tmp2:
        tr = Trainer(cfg, data, tmp)
        comp = Trainer(dataclasses.replace(cfg, cma_step="compiled"), data, tmp2)
        for _ in range(30):  # warm-up; the distribution moves off its start
            tr.step()
            comp.step()
        runs = {"trainer": tr.step, "compiled": comp.step, "big ops": _skeleton(tr, False),
                "+ small ops": _skeleton(tr, True)}  # fmt: skip
        for f in runs.values():
            for _ in range(5):
                f()
        res: dict[str, list[float]] = {k: [] for k in runs}
        keys = list(runs)
        for r in range(rounds):
            for k in keys if r % 2 == 0 else keys[::-1]:
                t0 = time.perf_counter()
                for _ in range(per_round):
                    runs[k]()
                res[k].append((time.perf_counter() - t0) / per_round)
    return {k: 1e3 * float(np.median(v)) for k, v in res.items()}


def report(ms: dict[str, float]) -> str:
    lines = ["PD-LIF generation, P = 50, T = 1150: ms (generations/s), medians of interleaved"
             " rounds"]  # fmt: skip
    base = ms["trainer"]
    for k, v in ms.items():
        lines.append(f"  {k:<12}{v:7.2f} ms {1e3 / v:7.0f}/s {base / v:6.2f}x the trainer")
    lines.append("compiled: the trainer with --cma-step compiled; big ops: a step of only its"
                 " big operations;\n+ small ops: with the ~20 torch operations a step"
                 " bit-identical to EvoTorch's keeps. Target 250/s (4 ms).")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--per-round", type=int, default=100)
    args = ap.parse_args(argv)
    print(report(bench(args.rounds, args.per_round)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
