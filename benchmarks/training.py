"""Training throughput: generations/s of short imitation runs, split into simulation and
CMA-ES update, each beside a baseline measured in the same run, rounds interleaved.

Baselines: for a full covariance (PD-LIF, d = 361), the same trainer with EvoTorch's own
``update_C`` (its (popsize, d, d) rank-mu temporary); for a separable one (I-IWTA-LIF,
d = 2,001; R-IWTA-LIF, d = 3,601), the same trainer with the prefetched draw forced on
(``prefetch = True``, ours) and off (the baseline), whatever the default picks (off beside
spinning OpenMP threads). No test-loss evaluations (``test_every`` beyond the run), so
"cma ms" is the CMA-ES step with the session's bookkeeping. The separable baseline gives
the same numbers as ours, bit for bit (checked at the end of each run); the stock update
agrees to rounding (tested).
Also: the CMA-ES step alone at d = 361 against EvoTorch's ``CMAES`` class, and the
per-individual torch loop's simulation time for one generation.

Run: `.venv/bin/python benchmarks/training.py [--generations 300]`; `make bench` runs a
short version.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from blimp_snn_core import dataset as D
from blimp_snn_core.population import torch_backend
from blimp_snn_core.spec import dense
from blimp_snn_core.training import cmaes
from blimp_snn_core.training.trainer import TrainConfig, Trainer

NETS = (("pd", "lif"), ("i", "iwta"), ("pd", "riwta"), ("i", "riwta"))


def _as_tensor(values, like):
    import torch

    return torch.as_tensor(values, dtype=like.dtype)


class _Timed:
    """A trainer whose fitness calls are timed (wall), so a generation splits into
    simulation (with the loss) and everything else (CMA-ES, bookkeeping)."""

    def __init__(self, tr: Trainer) -> None:
        self.tr, self.sim = tr, 0.0
        inner = tr._fitness

        def timed(genes):
            t0 = time.perf_counter()
            out = inner(genes)
            self.sim += time.perf_counter() - t0
            return out

        tr.searcher.problem._objective_func = lambda x: _as_tensor(timed(x.numpy()), x)

    def run(self, n: int) -> tuple[float, float, float]:
        """(wall, simulation wall, process CPU) per generation over ``n`` generations."""
        self.sim = 0.0
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n):
            self.tr.step()
        return ((time.perf_counter() - t0) / n, self.sim / n, (time.process_time() - c0) / n)


def _trainer(net: str, hidden: str, data, tmp: str, baseline: bool) -> Trainer:
    cfg = TrainConfig(net=net, hidden=hidden, generations=10**9, seed=0, test_every=10**9,
                      checkpoint_every=10**9)  # fmt: skip
    tr = Trainer(cfg, data, tmp)
    if tr.separable:
        tr.searcher.prefetch = not baseline
    elif baseline:  # EvoTorch's own covariance update, same everything else
        tr.searcher.update_C = cmaes.CMAES.update_C.__get__(tr.searcher)
    return tr


def bench(generations: int = 100, rounds: int = 6, nets=NETS) -> list[dict]:
    """Per net: ours and the baseline trained side by side (same seed, same data),
    ``rounds`` alternating rounds of ``generations / rounds`` generations each; medians."""
    rows = []
    for net, hidden in nets:
        data = D.build(net, count=8, seed=0)
        per_round = max(1, generations // rounds)
        with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
            runs = {"ours": _Timed(_trainer(net, hidden, data, a, False)),
                    "baseline": _Timed(_trainer(net, hidden, data, b, True))}  # fmt: skip
            for r in runs.values():
                r.run(3)  # warm-up (numba compilation, caches)
            res: dict[str, list] = {k: [] for k in runs}
            for i in range(rounds):
                for k in (("ours", "baseline") if i % 2 == 0 else ("baseline", "ours")):
                    res[k].append(runs[k].run(per_round))
            tr = runs["ours"].tr
            # Prefetching changes no number: the two runs must still agree bit for bit.
            # (The stock update_C rounds differently, so those runs drift apart.)
            same = (bool(np.array_equal(tr.searcher.m.numpy(),
                                        runs["baseline"].tr.searcher.m.numpy()))
                    if tr.separable else None)  # fmt: skip
        med = {k: np.median(np.array(v), axis=0) for k, v in res.items()}
        rows.append({
            "net": f"{net.upper()}-{hidden}", "dim": tr.spec.size, "separable": tr.separable,
            "gen_per_s": 1 / med["ours"][0], "sim_ms": 1e3 * med["ours"][1],
            "update_ms": 1e3 * (med["ours"][0] - med["ours"][1]),
            "cpu_ms": 1e3 * med["ours"][2],
            "base_gen_per_s": 1 / med["baseline"][0],
            "base_update_ms": 1e3 * (med["baseline"][0] - med["baseline"][1]),
            "baseline": "no prefetch" if tr.separable else "stock update_C",
            "same_result": same,
        })  # fmt: skip
    return rows


VARIANTS = (("float64", "evotorch"), ("float32", "evotorch"), ("float64", "compiled"),
            ("float32", "compiled"))
"""(precision, cma_step) of :func:`precision`; the first is the default and the baseline."""


def precision(generations: int = 120, rounds: int = 6, net: str = "pd",
              hidden: str = "lif") -> dict:
    """The same trainer in the four (``precision``, ``cma_step``) variants, rounds
    interleaved: float32 simulation and the compiled CMA-ES step against the default
    (float64, EvoTorch's step); per variant, whether its search distribution is still the
    default's numbers at the end (float32: while every generation ranks the same;
    compiled: never exactly, it rounds otherwise, so how far apart)."""
    data = D.build(net, count=8, seed=0)
    per_round = max(1, generations // rounds)
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for p, c in VARIANTS:
            cfg = TrainConfig(net=net, hidden=hidden, generations=10**9, seed=0,
                              test_every=10**9, checkpoint_every=10**9, precision=p,
                              cma_step=c)  # fmt: skip
            runs[p, c] = _Timed(Trainer(cfg, data, Path(tmp) / f"{p}_{c}"))
            runs[p, c].run(3)
        res: dict[tuple, list] = {k: [] for k in runs}
        for i in range(rounds):
            for k in (VARIANTS if i % 2 == 0 else VARIANTS[::-1]):
                res[k].append(runs[k].run(per_round))
        m0 = runs[VARIANTS[0]].tr.searcher.m.numpy()
        apart = {k: float(np.abs(r.tr.searcher.m.numpy() - m0).max()) for k, r in runs.items()}
    med = {k: np.median(np.array(v), axis=0) for k, v in res.items()}
    return {"net": f"{net.upper()}-{hidden}", "generations": 3 + rounds * per_round,
            "variants": {k: {"gen_per_s": 1 / med[k][0], "sim_ms": 1e3 * med[k][1],
                             "m_apart": apart[k]} for k in VARIANTS}}  # fmt: skip


def cma_step(rounds: int = 8, steps: int = 20, dim: int = 361) -> dict:
    """CMA-ES step alone (trivial objective), ours (the default: the next draw prefetched
    on a helper thread) against ours without the prefetch, the compiled step (``compiled``,
    prefetched) and EvoTorch's ``CMAES`` class,
    popsize 50, full covariance, one torch thread; medians of interleaved rounds of 20
    steps (and, for ours and the compiled step, of 100: the other searchers' matrices then
    leave the caches far less often, as in training, where one searcher steps). CPU is the
    process's (the helper's draw included) and the calling thread's."""
    import torch

    torch.set_num_threads(1)

    def make():
        return cmaes.make_searcher(lambda x: x.sum(axis=1), dim, seed=0,
                                   center=np.full(dim, 0.5), stdev=0.1, popsize=50,
                                   separable=False, resample=False)  # fmt: skip

    ours, serial, compiled, stock = make(), make(), make(), make()
    ours.prefetch, serial.prefetch = True, False
    compiled.prefetch, compiled.compiled = True, True
    stock.__class__ = cmaes.CMAES
    runs = (("ours", ours), ("serial", serial), ("compiled", compiled), ("stock", stock))
    res: dict[str, list] = {k: [] for k, _ in runs}
    for _, s in runs:
        for _ in range(5):
            s.step()
    for _ in range(rounds):
        for k, s in runs:
            n = max(2, steps // 10) if k == "stock" else steps
            t0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
            for _ in range(n):
                s.step()
            res[k].append(((time.perf_counter() - t0) / n, (time.process_time() - p0) / n,
                           (time.thread_time() - c0) / n))  # fmt: skip
    long = {"ours": [], "compiled": []}  # rounds of 100 steps: a searcher stepping alone
    for _ in range(3):
        for k, s in (("ours", ours), ("compiled", compiled)):
            t0 = time.perf_counter()
            for _ in range(100):
                s.step()
            long[k].append((time.perf_counter() - t0) / 100)
    med = {k: np.median(np.array(v), axis=0) * 1e3 for k, v in res.items()}
    return {"dim": dim, "alone_ms": {k: 1e3 * float(np.median(v)) for k, v in long.items()},
            "wall_ms": med["ours"][0], "cpu_ms": med["ours"][1],
            "thread_cpu_ms": med["ours"][2], "serial_wall_ms": med["serial"][0],
            "serial_cpu_ms": med["serial"][1], "compiled_wall_ms": med["compiled"][0],
            "stock_wall_ms": med["stock"][0]}  # fmt: skip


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


def report(rows: list[dict], step: dict | None = None, naive: bool = True,
           prec: dict | None = None) -> str:
    lines = [
        "Training, population 50, float64, numba backend; medians of interleaved rounds",
        f"{'net':<12}{'genes':>7}{'cov':>6}{'gen/s':>8}{'sim ms':>8}{'cma ms':>8}"
        f"{'50k gens':>10}   {'baseline':<16}{'gen/s':>7}{'cma ms':>8}{'ratio':>7}"
        + (f"{'naive sim ms':>14}" if naive else ""),
    ]
    for r in rows:
        line = (
            f"{r['net']:<12}{r['dim']:>7}{'sep' if r['separable'] else 'full':>6}"
            f"{r['gen_per_s']:>8.1f}{r['sim_ms']:>8.2f}{r['update_ms']:>8.2f}"
            f"{50000 / r['gen_per_s'] / 60:>6.1f} min   {r['baseline']:<16}"
            f"{r['base_gen_per_s']:>7.1f}{r['base_update_ms']:>8.2f}"
            f"{r['gen_per_s'] / r['base_gen_per_s']:>6.2f}x"
        )
        if naive:
            line += f"{naive_sim_ms(*r['net'].lower().split('-')):>14.0f}"
        if r["same_result"] is False:
            line += "  (RESULTS DIFFER from the baseline)"
        lines.append(line)
    lines.append(
        "cma ms: a generation's wall time outside the fitness (CMA-ES step, bookkeeping;"
        " no test losses);"
        " baseline: the same trainer\nwith EvoTorch's own update_C (full covariance; same"
        " maths, other rounding) or without the\nprefetched draw (separable; the same numbers,"
        " checked)."
    )
    if naive:
        lines.append("naive sim: per-individual torch loop, one generation (50 individuals).")
    if step:
        lines.append(
            f"CMA-ES step alone, d = {step['dim']}, popsize 50, full: {step['wall_ms']:.2f} ms "
            f"wall, {step['cpu_ms']:.2f} ms CPU ({step['thread_cpu_ms']:.2f} on the calling "
            f"thread, the rest the prefetched draw);\nwithout the prefetch "
            f"{step['serial_wall_ms']:.2f} ms wall, {step['serial_cpu_ms']:.2f} ms CPU; the "
            f"compiled step {step['compiled_wall_ms']:.2f} ms wall; "
            f"EvoTorch's CMAES {step['stock_wall_ms']:.1f} ms "
            f"({step['stock_wall_ms'] / step['wall_ms']:.0f}x);\nin rounds of 100 steps (a"
            f" searcher stepping alone; above: rounds of 20 beside the others) ours "
            f"{step['alone_ms']['ours']:.2f} ms, the compiled step "
            f"{step['alone_ms']['compiled']:.2f} ms."
        )
    if prec:
        v = prec["variants"]
        base = v[VARIANTS[0]]["gen_per_s"]
        lines.append(f"{prec['net']}, --precision and --cma-step, same rounds, "
                     f"{prec['generations']} generations each:")  # fmt: skip
        for (p, c), r in v.items():
            apart = ("the default run" if (p, c) == VARIANTS[0] else
                     "m equal to the default's" if r["m_apart"] == 0 else
                     f"m {r['m_apart']:.1e} from the default's")  # fmt: skip
            lines.append(f"  {p} {c:<9}{r['gen_per_s']:7.1f} gen/s (sim {r['sim_ms']:.2f} ms)"
                         f" {r['gen_per_s'] / base:5.2f}x   {apart}")  # fmt: skip
    lines.append("targets: PD-LIF >= 250 gen/s, R-IWTA-LIF >= 40 gen/s, CMA-ES step <= 2 ms.")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--generations", type=int, default=300,
                    help="generations per trainer and net (default 300)")  # fmt: skip
    args = ap.parse_args(argv)
    rows = bench(args.generations)
    print(report(rows, cma_step(), prec=precision(args.generations)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
