"""Summarise docs/compare_cma_step.sh: the compiled CMA-ES step against EvoTorch's.

    bash docs/compare_cma_step.sh                     # runs/cma_step/<prec>_<step>_s<seed>/
    .venv/bin/python docs/summarise_cma_step.py [--store]

Prints a markdown table (the one in docs/training.md, "CMA-ES step"): per seed and
precision, the best test loss of each step after the runs' generations, the generation
where the two runs part (the first whose best train loss differs by more than 1e-9
relative: before it they are the same run up to rounding) and the largest relative
difference of the best train loss before that. No speeds: the runs ran one after another
on a shared machine (benchmarks/training.py times the steps side by side). ``--store``
first copies each run's log to docs/training_runs/cma_step/<name>/log.csv.gz; without
runs/ it reads those copies.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import io
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "runs" / "cma_step"
STORE = ROOT / "docs" / "training_runs" / "cma_step"


def read_log(name: str) -> list[dict[str, str]] | None:
    raw, packed = RUNS / name / "log.csv", STORE / name / "log.csv.gz"
    if raw.exists():
        text = raw.read_text()
    elif packed.exists():
        text = gzip.decompress(packed.read_bytes()).decode()
    else:
        return None
    return list(csv.DictReader(io.StringIO(text)))


def parted(a: list[dict[str, str]], b: list[dict[str, str]]) -> int | None:
    """The first generation whose best train loss differs by more than 1e-9 relative."""
    for ra, rb in zip(a, b, strict=False):
        x, y = float(ra["train_best"]), float(rb["train_best"])
        if abs(x - y) > 1e-9 * max(abs(x), abs(y)):
            return int(ra["generation"])
    return None


def largest_gap(a: list[dict[str, str]], b: list[dict[str, str]], until: int | None) -> float:
    """The largest relative difference of the best train loss before the runs part."""
    gaps = [abs(float(ra["train_best"]) - float(rb["train_best"])) / abs(float(ra["train_best"]))
            for ra, rb in zip(a, b, strict=False)
            if until is None or int(ra["generation"]) < until]  # fmt: skip
    return max(gaps, default=0.0)


def table() -> str:
    lines = ["| seed | precision | best test loss, EvoTorch's step | compiled step | runs part at"
             " generation | best train loss, largest relative gap before |",
             "|---:|---|---:|---:|---:|---:|"]  # fmt: skip
    seeds = sorted({int(p.name.rsplit("_s", 1)[1]) for base in (RUNS, STORE) if base.exists()
                    for p in base.iterdir()})  # fmt: skip
    for s in seeds:
        for prec in ("float64", "float32"):
            ev, co = read_log(f"{prec}_evotorch_s{s}"), read_log(f"{prec}_compiled_s{s}")
            if not ev or not co or ev[-1]["generation"] != co[-1]["generation"]:
                continue  # (not run, or not finished)
            p = parted(ev, co)
            lines.append(
                f"| {s} | {prec} | {float(ev[-1]['best_test']):.4f} | "
                f"{float(co[-1]['best_test']):.4f} | "
                f"{'never' if p is None else p} (of {ev[-1]['generation']}) | "
                f"{largest_gap(ev, co, p):.1e} |"
            )
    return "\n".join(lines)


def store() -> None:
    for run in sorted(RUNS.iterdir()):
        log = run / "log.csv"
        if (run / "snn_pd_lif.json").exists() and log.exists():
            (STORE / run.name).mkdir(parents=True, exist_ok=True)
            with log.open("rb") as src, gzip.open(STORE / run.name / "log.csv.gz", "wb") as dst:
                shutil.copyfileobj(src, dst)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--store", action="store_true", help="copy the logs to docs/training_runs")
    args = ap.parse_args()
    if args.store:
        store()
    print(table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
