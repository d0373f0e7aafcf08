"""Today's code beside the code the performance issue measured, in the same run.

Why: the performance issue (11) gave its "now" figures from one run of the code of
2026-12-13 (commit ``e8b23eb``), and asks for same-run ratios where the machine is noisy.
This machine's speed swings by 25 % and more within an hour, so an absolute figure
measured today says little on its own about a target set against another hour's figure.
Here the issue's code and today's run the same measurements in alternating child
processes (then, now, now, then, ...), and each figure is given both ways: today's
absolute value against the target, and the gain over the issue-time code in the same run
against the gain the target asks of the issue's figure (250 generations/s over its 85:
2.94x).

Each version runs with its own defaults and its own shipped ``snn_full`` nets (what a
user of each got): the PD-LIF pair population (P = 50, T = 1,150, float64, numba), PD-LIF
and I-R-IWTA-LIF training generations/s, a PD-LIF generation's time outside the fitness
(the CMA-ES step and bookkeeping, as the issue-time benchmark split it), the CMA-ES step
alone (d = 361, popsize 50, full covariance, trivial objective) and the onboard
``snn_full`` step. Today's code also runs its opt-ins (``--precision float32 --cma-step
compiled``; the compiled step alone).

Each child process measures one group of figures (onboard, population, CMA-ES step,
training) for one version, today's code in one variant (default, opt-ins, floor); per
round and job the issue-time code's defaults and today's variant run back to back, order
alternating, and a gain is the median over rounds of each round's pair (the machine's
speed drifts over minutes, less over seconds).

Run (needs the git history; ~7 min): `.venv/bin/python benchmarks/baseline.py
[--rev e8b23eb] [--rounds 5] [--groups population,cma]`. Figures: docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
ISSUE_REV = "e8b23eb"
"""The last commit before the performance work (2026-12-13): the code the issue measured."""

NETS = [(h, c) for c in ("pair", "full") for h in ("lif", "iwta", "rlif", "riwta")]
"""Every hidden type and connectivity the population simulator runs."""
TARGETS = {
    "pop_lif_pair": ("PD-LIF pair, M individual-steps/s", 8.65, 25.0, "higher"),
    **{f"pop_{h}_{c}": (f"{h.upper()}/{c}, M individual-steps/s", None, 2.0, "higher")
       for h, c in NETS[1:]},
    "pd_lif_gen_s": ("PD-LIF generations/s", 85.0, 250.0, "higher"),
    "i_riwta_gen_s": ("I-R-IWTA-LIF generations/s", 15.0, 40.0, "higher"),
    "outside_ms": ("PD-LIF outside the fitness, ms", 5.7, 2.0, "lower"),
    "cma_step_ms": ("CMA-ES step alone, ms", 5.7, 2.0, "lower"),
    "onboard_median_us": ("onboard snn_full median, us", 19.1, 10.0, "lower"),
    "onboard_p99_us": ("onboard snn_full p99, us", 39.5, 20.0, "lower"),
}  # fmt: skip
"""Per figure: its name, the issue's figure (the middle where it gives a range: 8.2-9.1
M/s, p99 38-41 us; its 5.7 ms "CMA-ES update per generation" stands for both CMA-ES
rows), the target, and which way is better. Where the issue gives no figure of its own
(None: "every other net type", 4.5-9 M/s), the target is a gain over the same run's
issue-time code ("at least 2x today")."""
VARIANTS = ("", " float32 compiled", " compiled", " floor")
"""Today's opt-ins, measured beside the defaults (keys: figure + variant), and the floors:
only the big operations of the same maths on single-thread library kernels
(:func:`_generation_floor`, :func:`_step_floor`)."""


# -- the child: one version's measurements ------------------------------------------------
def _median_call(fn, repeats: int) -> float:
    """Median seconds of ``repeats`` calls. (Not population.py's ``_median_time``: the
    issue-time child must import nothing that needs today's package API.)"""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _population(hidden: str = "lif", conn: str = "pair") -> float:
    """M individual-steps/s of a PD net population (P = 50, T = 1,150, float64, numba)."""
    from blimp_snn_core.population import simulate
    from blimp_snn_core.spec import NetSpec

    spec = NetSpec.for_net("pd", hidden, conn)
    rng = np.random.default_rng(0)
    values = spec.random(rng, 50)
    errors = rng.normal(0.0, 0.3, (1, 1150))

    def run() -> None:
        simulate(spec, values, errors, backend="numba")

    for _ in range(3):
        run()
    return 50 * 1150 / _median_call(run, 15) / 1e6


def _generations(net: str, hidden: str, gens: int, **extra) -> tuple[float, float]:
    """Generations/s of a trainer, and its ms a generation outside the fitness (the
    CMA-ES step and the bookkeeping: the issue's "CMA-ES update per generation")."""
    from blimp_snn_core import dataset as D
    from blimp_snn_core.training.trainer import TrainConfig, Trainer

    data = D.build(net, count=8, seed=0)
    cfg = TrainConfig(net=net, hidden=hidden, generations=10**9, seed=0, test_every=10**9,
                      checkpoint_every=10**9, **extra)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        tr = Trainer(cfg, data, tmp)
        if extra.get("cma_step") == "compiled" and not tr.searcher.compiled:
            raise SystemExit("the trainer did not take the compiled CMA-ES step")
        problem, sim = tr.searcher.problem, [0.0]
        inner = problem._objective_func  # (both versions: EvoTorch's Problem)

        def timed(x):
            t0 = time.perf_counter()
            out = inner(x)
            sim[0] += time.perf_counter() - t0
            return out

        problem._objective_func = timed
        for _ in range(5):
            tr.step()
        sim[0] = 0.0
        t0 = time.perf_counter()
        for _ in range(gens):
            tr.step()
        total = time.perf_counter() - t0
    return gens / total, 1e3 * (total - sim[0]) / gens


def _cma_step(**extra) -> float:
    import torch

    from blimp_snn_core.training import cmaes

    torch.set_num_threads(1)
    s = cmaes.make_searcher(lambda x: x.sum(axis=1), 361, seed=0, center=np.full(361, 0.5),
                            stdev=0.1, popsize=50, separable=False, resample=False,
                            **extra)  # fmt: skip
    if extra.get("compiled") and not (s.compiled and cmaes._compiled_after_ranking()):
        raise SystemExit("the compiled CMA-ES step is not available here (numba?)")
    for _ in range(10):
        s.step()
    rounds = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(60):
            s.step()
        rounds.append((time.perf_counter() - t0) / 60)
    return 1e3 * float(np.median(rounds))


def _step_floor() -> float:
    """ms of only the big operations on a step's critical path (d = 361, popsize 50,
    float64, one torch thread, hot): ``A z``, ``m + sigma y``, two argsorts, the
    covariance update as one ``addmm`` over all 50 samples and the rank-one row (active
    CMA weights every sample) and the Cholesky factorisation; the normal draw left out
    (prefetched on the second core, as the real step does). Why: the least any step built
    on these single-thread library kernels can cost here, whatever its Python (a step
    with its big operations on both cores, or another factorisation, is not bounded by it;
    docs/benchmarks.md). The same operations took 1.3 or 1.75 ms depending on where the
    allocator put the matrices (in a fresh process the slower, in a second setup the
    faster: cache-set conflicts, presumably), so this takes the best of three setups."""
    import torch

    torch.set_num_threads(1)
    d, n = 361, 50
    gen = torch.Generator().manual_seed(0)
    best = float("inf")
    for _ in range(3):
        g = torch.randn(d, d, generator=gen, dtype=torch.float64)
        C = g @ g.T / d + torch.eye(d, dtype=torch.float64)
        A = torch.linalg.cholesky(C)
        m = torch.full((d,), 0.5, dtype=torch.float64)
        zs = torch.randn((n, d), generator=gen, dtype=torch.float64)
        rows = torch.zeros((n + 1, d), dtype=torch.float64)  # (row n: the rank-one term's)

        def one(A=A, C=C, m=m, zs=zs, rows=rows) -> None:
            ys = (A @ zs.T).T
            xs = m.unsqueeze(0) + 0.1 * ys  # (sigma 0.1)
            ranks = torch.argsort(torch.argsort(xs[:, 0]))
            rows[:n] = ys[ranks]
            torch.linalg.cholesky(torch.addmm(C, rows.T, rows, beta=0.99, alpha=1e-4))

        for _ in range(10):
            one()
        best = min(best, 1e3 * _median_call(lambda: [one() for _ in range(60)], 5) / 60)
    return best


def _generation_floor() -> float:
    """Generations/s of a PD-LIF generation made of the real float32 fitness and, around
    it, only a step's big operations (``step_floor.py``'s skeleton, the draw left out as
    in :func:`_step_floor`)."""
    from step_floor import _skeleton  # (benchmarks/, this script's folder)

    from blimp_snn_core import dataset as D
    from blimp_snn_core.training.trainer import TrainConfig, Trainer

    data = D.build("pd", count=8, seed=0)
    cfg = TrainConfig(net="pd", hidden="lif", generations=10**9, seed=0, test_every=10**9,
                      checkpoint_every=10**9, precision="float32", cma_step="compiled")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        tr = Trainer(cfg, data, tmp)
        for _ in range(30):
            tr.step()
        one = _skeleton(tr, small_ops=False, draw=False)
        for _ in range(5):
            one()
        return 60 / _median_call(lambda: [one() for _ in range(60)], 5)


def _onboard(steps: int = 20000, replays: int = 3) -> tuple[float, float]:
    """Median and p99 (medians over replays of the same errors from a reset) of the
    shipped ``snn_full`` step, microseconds."""
    from blimp_snn_core.controllers import build_controller

    ctl = build_controller("snn_full")  # each version's shipped pair
    errors = np.random.default_rng(1).normal(0, 0.4, steps).tolist()
    clock = time.perf_counter_ns
    med, p99 = [], []
    for r in range(replays + 1):
        ctl.reset()
        t = np.empty(len(errors))
        for k, e in enumerate(errors):
            t0 = clock()
            ctl.step(e)
            t[k] = clock() - t0
        if r:  # (the first pass warms up)
            med.append(np.median(t) / 1e3)
            p99.append(np.percentile(t, 99) / 1e3)
    return float(np.median(med)), float(np.median(p99))


JOBS = (("onboard", ""), ("population", ""), ("cma", ""), ("cma", " compiled"),
        ("cma", " floor"), ("training", ""), ("training", " float32 compiled"),
        ("training", " floor"))
"""What one child process measures: a group of figures and a variant of today's code
(the issue-time code measures the default beside each)."""


def measure(now: bool, group: str, variant: str) -> dict[str, float]:
    """This process's figures of ``group``: today's code in ``variant``, or (``now``
    False) the issue-time code's defaults, keyed for pairing with that variant."""
    v = variant if now else ""
    out: dict[str, float] = {}
    if group == "onboard":
        out["onboard_median_us"], out["onboard_p99_us"] = _onboard()
    elif group == "population":
        for hidden, conn in NETS:
            out[f"pop_{hidden}_{conn}"] = _population(hidden, conn)
    elif group == "cma":
        run = {"": _cma_step, " compiled": lambda: _cma_step(compiled=True),
               " floor": _step_floor}[v]  # fmt: skip
        out["cma_step_ms"] = run()
    elif group == "training" and v == " floor":
        out["pd_lif_gen_s"] = _generation_floor()
    elif group == "training":
        fast = {"precision": "float32", "cma_step": "compiled"} if v else {}
        out["pd_lif_gen_s"], out["outside_ms"] = _generations("pd", "lif", 300, **fast)
        if not variant:
            out["i_riwta_gen_s"], _ = _generations("i", "riwta", 40)
    else:
        raise ValueError(f"unknown group {group!r}")
    return {k + variant: x for k, x in out.items()}


# -- the parent: alternate the versions, read the gains -------------------------------------
def extract(rev: str, into: Path) -> Path:
    """The package and params of ``rev`` (from git) under ``into``."""
    git = ["git", "-C", str(REPO)]
    found = subprocess.run([*git, "cat-file", "-e", f"{rev}^{{commit}}"], capture_output=True,
                           text=True)  # fmt: skip
    if found.returncode != 0:
        raise SystemExit(f"baseline: commit {rev} is not in {REPO} ({found.stderr.strip()}); "
                         "this needs the history (a shallow clone: git fetch --unshallow)")
    archive = subprocess.run([*git, "archive", rev, "blimp_snn_core", "params"], check=True,
                             capture_output=True).stdout  # fmt: skip
    path = into / "tree.tar"
    path.write_bytes(archive)
    with tarfile.open(path) as tar:
        tar.extractall(into / rev, filter="data")
    return into / rev


def _child(root: Path, now: bool, group: str, variant: str) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(root), "BLIMP_SNN_PARAMS": str(root / "params")}
    who = "now" if now else "then"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", who, "--group", group,
           "--variant", variant]  # fmt: skip
    res = subprocess.run(cmd, env=env, cwd=root, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"the {who} child ({group}{variant}) failed:\n{res.stderr}")
    for line in res.stderr.splitlines():  # (warnings: shown, not swallowed)
        print(f"[{who} {group}{variant}] {line}", file=sys.stderr)
    return json.loads(res.stdout.strip().splitlines()[-1])


def bench(rev: str = ISSUE_REV, rounds: int = 5,
          groups: tuple[str, ...] = ()) -> dict[str, dict[str, list[float]]]:  # fmt: skip
    """Per version ("then", "now"), each figure's values over the rounds. Per round and
    job (group, variant of today's code) the two versions run back to back, the order
    alternating, so each pair of values shares the machine's state of those seconds.
    ``groups``: only those groups' jobs (default all)."""
    res: dict[str, dict[str, list[float]]] = {"then": {}, "now": {}}
    jobs = [(g, v) for g, v in JOBS if not groups or g in groups]
    with tempfile.TemporaryDirectory() as tmp:
        roots = {"then": extract(rev, Path(tmp)), "now": REPO}
        for r in range(rounds):
            for group, variant in jobs:
                for v in ("then", "now") if r % 2 == 0 else ("now", "then"):
                    for k, x in _child(roots[v], v == "now", group, variant).items():
                        res[v].setdefault(k, []).append(x)
    return res


def rows(res: dict[str, dict[str, list[float]]]) -> list[dict]:
    """One row per figure and variant: the medians, the gain and the gain needed."""
    med = {v: {k: float(np.median(x)) for k, x in f.items()} for v, f in res.items()}
    out = []
    for key, (name, issue, target, better) in TARGETS.items():
        for variant in VARIANTS:
            if key + variant not in med["now"]:
                continue
            then, now = med["then"][key], med["now"][key + variant]
            higher = better == "higher"
            pairs = zip(res["then"][key + variant], res["now"][key + variant], strict=True)
            gain = float(np.median([b / a if higher else a / b for a, b in pairs]))
            if issue is None:  # (a gain target)
                need, met = target, gain >= target
            else:
                need = target / issue if higher else issue / target
                met = now >= target if higher else now <= target
            if variant == " floor":  # (a bound, not a result: no "met")
                met = None
            out.append({"figure": name + (f" ({variant.strip()})" if variant else ""),
                        "issue": issue, "target": target, "then": then, "now": now,
                        "gain": gain, "needed": need, "met": met})  # fmt: skip
    return out


def report(res: dict[str, dict[str, list[float]]], rev: str = ISSUE_REV) -> str:
    n = len(next(iter(res["then"].values())))
    lines = [f"Today's code against the issue's ({rev}), alternating processes, {n} rounds "
             "each; medians",
             f"{'figure':<46}{'issue':>7}{'target':>7}{'then':>8}{'now':>8}  met"
             f"{'gain':>8}{'needed':>8}"]  # fmt: skip
    for r in rows(res):
        issue = "-" if r["issue"] is None else f"{r['issue']:.1f}"
        target = f"{r['target']:.1f}" + ("x" if r["issue"] is None else "")
        met = "-" if r["met"] is None else "yes" if r["met"] else "no"
        lines.append(f"{r['figure']:<46}{issue:>7}{target:>7}{r['then']:>8.2f}"
                     f"{r['now']:>8.2f}  {met:<3}{r['gain']:>7.2f}x{r['needed']:>7.2f}x")
    lines.append("issue: the issue's figure; then, now: this run's medians, the issue-time "
                 "code's (the runs paired with\nthe defaults) and today's, each with its "
                 "defaults and shipped nets (in brackets: today's opt-ins; floor:\nonly the "
                 "big operations of the same maths); met: now against the target (a target "
                 "in x: the gain);\ngain: the median over rounds of now over then (times: then"
                 " over now), each round's pair run back to\nback, a variant's over the "
                 "issue-time runs of its own job; needed: the gain the target asks of the\n"
                 "issue's figure.")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rev", default=ISSUE_REV, help=f"the older code (default {ISSUE_REV})")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--groups", default="",
                    help=f"comma-separated, of {', '.join(sorted({g for g, _ in JOBS}))} "
                    "(default all)")  # fmt: skip
    ap.add_argument("--child", choices=("then", "now"), help=argparse.SUPPRESS)
    ap.add_argument("--group", choices=sorted({g for g, _ in JOBS}), help=argparse.SUPPRESS)
    ap.add_argument("--variant", default="", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    if args.child:
        import blimp_snn_core

        here = Path(blimp_snn_core.__file__).resolve()
        if not here.is_relative_to(Path.cwd().resolve()):  # (an install shadowing the tree)
            raise SystemExit(f"{args.child}: imported {here}, not the tree in {Path.cwd()}")
        print(json.dumps(measure(args.child == "now", args.group, args.variant)))
        return 0
    groups = tuple(g for g in args.groups.split(",") if g)
    known = {g for g, _ in JOBS}
    if set(groups) - known:
        ap.error(f"--groups: {', '.join(sorted(set(groups) - known))} not in "
                 f"{', '.join(sorted(known))}")  # fmt: skip
    print(report(bench(args.rev, args.rounds, groups), args.rev))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
