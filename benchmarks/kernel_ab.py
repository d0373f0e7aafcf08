"""The population kernel at a git revision against the working tree's, in one process.

Why: kernel changes here are worth 3-20 %, and this machine's speed moves more than that
from one minute to the next, so the two kernels are loaded side by side
(``numba_backend.py`` of ``REV`` from ``git show``, as a module of its own) and timed in
alternating rounds on the same nets and inputs; the figure is the median of the rounds'
new/old ratios. Each type's outputs are also compared bit for bit. Per core by default
(one numba thread, the calling thread's CPU time, every type in the per-individual
kernel); ``--wall`` times the crew on every thread with the default kernels (LIF/pair in
its lane kernel), as training runs them.

Run: ``.venv/bin/python benchmarks/kernel_ab.py REV [--rounds 11] [--types rlif/pair,...]``
(set ``NUMBA_NUM_THREADS=1`` for the per-core figures). Figures: docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np

from blimp_snn_core.population import numba_backend as new
from blimp_snn_core.spec import CONNECTIVITIES, HIDDEN_TYPES, NetSpec

ROOT = Path(__file__).resolve().parent.parent
TYPES = tuple(f"{h}/{c}" for c in CONNECTIVITIES for h in HIDDEN_TYPES)


def load_at(rev: str, folder: Path) -> ModuleType:
    """``numba_backend`` as it was at ``rev``, as a module of its own (own numba cache)."""
    src = subprocess.run(
        ["git", "show", f"{rev}:blimp_snn_core/population/numba_backend.py"],
        capture_output=True, text=True, check=True, cwd=ROOT,
    ).stdout  # fmt: skip
    name = f"blimp_snn_core.population.numba_backend_{rev.replace('-', '_')}"
    path = folder / f"{name.rsplit('.', 1)[1]}.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # (numba's cache pickles refer to the module by name)
    spec.loader.exec_module(mod)
    return mod


def compare(old: ModuleType, net: str, rounds: int, wall: bool, pop: int = 48,
            steps: int = 1150) -> tuple[float, float, float, bool]:  # fmt: skip
    """(old M/s, new M/s, median new/old, bit-equal) for ``net`` ("hidden/connectivity")."""
    hidden, conn = net.split("/")
    rng = np.random.default_rng(0)
    errors = np.cumsum(rng.normal(0, 0.02, (1, steps)), axis=1)
    spec = NetSpec.for_net("pd", hidden, conn)
    values = spec.random(rng, pop)
    lanes = None if wall else False
    clock = time.perf_counter if wall else time.thread_time
    a = old.simulate(spec, values, errors, lanes=lanes)[0]
    b = new.simulate(spec, values, errors, lanes=lanes)[0]
    same = bool(np.array_equal(a.view(np.uint8), b.view(np.uint8)))
    rates: dict[str, list[float]] = {"old": [], "new": []}
    for r in range(rounds):
        order = (("old", old), ("new", new)) if r % 2 == 0 else (("new", new), ("old", old))
        for key, mod in order:
            t0 = clock()
            for _ in range(3):
                mod.simulate(spec, values, errors, lanes=lanes)
            rates[key].append(3 * pop * steps / (clock() - t0) / 1e6)
    ratio = float(np.median(np.array(rates["new"]) / np.array(rates["old"])))
    return float(np.median(rates["old"])), float(np.median(rates["new"])), ratio, same


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rev", help="the older code: a commit, tag or branch")
    ap.add_argument("--rounds", type=int, default=11)
    ap.add_argument("--types", default=",".join(TYPES), help="comma-separated hidden/conn")
    ap.add_argument("--wall", action="store_true",
                    help="wall time on every thread, default kernels (else one core's CPU)")
    args = ap.parse_args(argv)
    types = [t for t in args.types.split(",") if t]
    unknown = sorted(set(types) - set(TYPES))
    if unknown:
        ap.error(f"--types: {', '.join(unknown)} not in {', '.join(TYPES)}")
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    with tempfile.TemporaryDirectory() as tmp:
        try:
            old = load_at(args.rev, Path(tmp))
        except subprocess.CalledProcessError as exc:
            print(f"error: git show {args.rev}: {exc.stderr.strip()}", file=sys.stderr)
            return 2
        print(f"numba_backend at {args.rev} (old) against the working tree (new), "
              f"{'wall, every thread' if args.wall else 'one core, thread CPU'}, "
              f"{args.rounds} alternating rounds; M individual-steps/s, medians")  # fmt: skip
        for net in types:
            o, n, ratio, same = compare(old, net, args.rounds, args.wall)
            print(f"{net:11s} old {o:6.2f}  new {n:6.2f}  new/old {ratio:.3f}  "
                  f"{'bit-equal' if same else 'OUTPUTS DIFFER'}", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
