"""Training throughput by threading setup: one job alone and two jobs side by side, on
numba's default (workqueue, sleeping) threads, on spinning OpenMP threads, and on one
thread per job. Each configuration is a set of child processes (the threading layer is a
process-wide choice), run one after the other; ``--rounds`` repeats the whole list so
that each configuration is seen at more than one moment of a noisy machine.

Run: `.venv/bin/python benchmarks/threads.py [--seconds 10] [--rounds 2]`.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

JOB = """
import sys, time, tempfile
import numba
from blimp_snn_core import dataset as D
from blimp_snn_core.training.trainer import TrainConfig, Trainer
cfg = TrainConfig(net=sys.argv[1], hidden=sys.argv[2], generations=10**9, seed=0,
                  test_every=50, checkpoint_every=10**9)
tr = Trainer(cfg, D.build(sys.argv[1], count=8, seed=0), tempfile.mkdtemp())
for _ in range(20):
    tr.step()
t0, n = time.perf_counter(), 0
while time.perf_counter() - t0 < float(sys.argv[3]):
    tr.step()
    n += 1
print(numba.threading_layer(), numba.get_num_threads(), n / (time.perf_counter() - t0))
"""

CONFIGS = (
    ("one job, default (crew)", 1, {}),
    ("one job, numba workqueue threads", 1, {"NUMBA_THREADING_LAYER": "workqueue"}),
    ("one job, OpenMP threads", 1, {"NUMBA_THREADING_LAYER": "omp"}),
    ("one job, 1 thread", 1, {"NUMBA_NUM_THREADS": "1"}),
    ("two jobs, default (crew) each", 2, {}),
    ("two jobs, OpenMP threads each", 2, {"NUMBA_THREADING_LAYER": "omp"}),
    ("two jobs, 1 thread each", 2, {"NUMBA_NUM_THREADS": "1"}),
)


def run(jobs: int, env: dict, net: str, hidden: str, seconds: float) -> list[str]:
    """Start ``jobs`` training processes at once; each prints layer, threads, gen/s."""
    base = {k: v for k, v in os.environ.items()
            if k not in ("NUMBA_THREADING_LAYER", "NUMBA_NUM_THREADS")}  # fmt: skip
    procs = [subprocess.Popen([sys.executable, "-c", JOB, net, hidden, str(seconds)],
                              env={**base, **env}, stdout=subprocess.PIPE, text=True)
             for _ in range(jobs)]  # fmt: skip
    out = []
    for p in procs:
        text, _ = p.communicate(timeout=seconds + 300)
        layer, threads, rate = text.split()[-3:]
        out.append(f"{float(rate):.1f} ({layer}, {threads} threads)")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0, help="timed seconds per job")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--net", default="pd")
    ap.add_argument("--hidden", default="lif")
    args = ap.parse_args(argv)
    rows: dict[str, list[str]] = {name: [] for name, _, _ in CONFIGS}
    for _ in range(args.rounds):
        for name, jobs, env in CONFIGS:
            rows[name].append(" + ".join(run(jobs, env, args.net, args.hidden, args.seconds)))
    print(f"{args.net.upper()}-{args.hidden} training, P = 50: generations/s per job")
    for name, vals in rows.items():
        print(f"{name:<34}" + "   |   ".join(vals))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
