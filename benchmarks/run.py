"""Run every benchmark and print the figures: `make bench` or `.venv/bin/python benchmarks/run.py`.

Figures are medians over repeats, each beside a baseline measured in the same run, so
ratios stay meaningful on a noisy machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import closed_loop
import onboard
import population
import step_floor
import training


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pop", type=int, default=50, help="individuals (default 50)")
    ap.add_argument("--steps", type=int, default=1150, help="time steps (default 1150)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="pair connectivity only, 3 repeats")
    ap.add_argument("--blimps", type=int, default=8, help="closed loop: blimps each (default 8)")
    ap.add_argument("--ticks", type=int, default=3000, help="closed loop: ticks (default 3000)")
    ap.add_argument("--generations", type=int, default=60,
                    help="training: generations per trainer and net (default 60)")  # fmt: skip
    args = ap.parse_args(argv)
    conns = ("pair",) if args.quick else ("pair", "full")
    repeats = 3 if args.quick else args.repeats
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")  # fmt: skip
    print()
    print(onboard.report(onboard.bench()))
    print()
    rows = population.bench(args.pop, args.steps, repeats=repeats, connectivities=conns)
    print(population.report(rows, args.pop, args.steps))
    print()
    cl = closed_loop.bench(args.pop, args.blimps, args.ticks, repeats=repeats)
    open_loop = {r["net"].split("/")[0]: r["numba"] for r in rows if r["net"].endswith("/pair")}
    print(closed_loop.report(cl, args.pop, args.blimps, args.ticks, open_loop))
    print()
    nets = training.NETS[:1] + training.NETS[-1:] if args.quick else training.NETS
    print(training.report(training.bench(args.generations, nets=nets), training.cma_step(),
                          naive=not args.quick,
                          prec=training.precision(2 * args.generations)))  # fmt: skip
    print()
    print(step_floor.report(step_floor.bench(rounds=4 if args.quick else 8)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
