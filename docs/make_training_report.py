"""Build docs/training.md from the shipped training runs: tables, plots, closed-loop validation.

    bash docs/train_shipped.sh                          # the training runs (runs/ship/...)
    .venv/bin/python docs/make_training_report.py --ship  # copy nets to params/, write report

Reads runs/ship/<net>_<hidden>/ (log.csv and the controller file) and runs/data/<net>/,
rewrites the results section of docs/training.md (between its markers) and docs/img/*.png.
"""

from __future__ import annotations

import argparse
import csv
import math
import shutil
from itertools import product
from pathlib import Path

import numpy as np

from blimp_snn_core import evaluation as ev
from blimp_snn_core.controllers import DEFAULT_I_FILE, DEFAULT_PD_FILE, build_controller
from blimp_snn_core.dataset import Dataset
from blimp_snn_core.loss import loss, mae, pearson
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import REFERENCE_GAINS
from blimp_snn_core.plants import load_blimp_params
from blimp_snn_core.spec import HIDDEN_TYPES
from blimp_snn_core.training.sweep import HIDDEN_NAMES, PAPER_TABLE_II

ROOT = Path(__file__).resolve().parent.parent
RUNS, DATA = ROOT / "runs" / "ship", ROOT / "runs" / "data"
IMG = ROOT / "docs" / "img"
EQUAL_BUDGET = 10000


def log_rows(net: str, hidden: str) -> list[dict]:
    with (net_file(net, hidden).parent / "log.csv").open() as f:
        return [r for r in csv.DictReader(f) if r["test_mean"] != ""]


def best_at(rows: list[dict], generation: int) -> float:
    vals = [float(r["best_test"]) for r in rows if int(r["generation"]) <= generation]
    return vals[-1] if vals else math.nan


def run_dirs(net: str, hidden: str) -> list[Path]:
    """All training runs of one net type: seed 0 and any extra seeds (``_sN``)."""
    dirs = [RUNS / f"{net}_{hidden}", *sorted(RUNS.glob(f"{net}_{hidden}_s*"))]
    return [d for d in dirs if (d / f"snn_{net}_{hidden}.json").exists()]


def net_file(net: str, hidden: str) -> Path:
    """The run kept for this type: lowest test loss over its seeds (the paper's selection)."""
    dirs = run_dirs(net, hidden)
    if not dirs:
        return RUNS / f"{net}_{hidden}" / f"snn_{net}_{hidden}.json"
    files = [d / f"snn_{net}_{hidden}.json" for d in dirs]
    return min(files, key=lambda f: ControllerFile.load(f).provenance["test_loss"])


def seed_table() -> str:
    lines = ["| net | hidden | seed | generations | test loss at 10,000 | final test loss | kept |",
             "|---|---|---:|---:|---:|---:|---|"]  # fmt: skip
    for net, h in product(("pd", "i"), HIDDEN_TYPES):
        dirs = run_dirs(net, h)
        if len(dirs) < 2:
            continue
        kept = net_file(net, h).parent
        for d in dirs:
            cf = ControllerFile.load(d / f"snn_{net}_{h}.json")
            with (d / "log.csv").open() as f:
                rows = [r for r in csv.DictReader(f) if r["test_mean"] != ""]
            lines.append(
                f"| {net.upper()} | {HIDDEN_NAMES[h]} | {cf.provenance['seed']} | "
                f"{cf.provenance['generations']:,} | {best_at(rows, EQUAL_BUDGET):.3f} | "
                f"{cf.provenance['test_loss']:.3f} | {'yes' if d == kept else ''} |"
            )
    return "\n".join(lines)


def outputs(cf: ControllerFile, error: np.ndarray) -> np.ndarray:
    net = cf.build()
    return np.array([net.step(e) for e in error.tolist()])


def loss_table(net: str, data: Dataset) -> tuple[str, dict[str, np.ndarray]]:
    lines = [
        f"| hidden | genes | test loss at {EQUAL_BUDGET:,} gen. | final (generations) | "
        "MAE (V) | Pearson | paper |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    outs = {}
    test = data.test[0]
    for h in HIDDEN_TYPES:
        if not net_file(net, h).exists():
            continue
        cf = ControllerFile.load(net_file(net, h))
        rows = log_rows(net, h)
        u = outputs(cf, test.error)
        outs[h] = u
        final_gen = int(rows[-1]["generation"])
        paper = PAPER_TABLE_II[h] if net == "pd" else "-"
        lines.append(
            f"| {HIDDEN_NAMES[h]} | {cf.spec.size:,} | {best_at(rows, EQUAL_BUDGET):.3f} | "
            f"{float(loss(u, test.target)):.3f} ({final_gen:,}) | "
            f"{float(mae(u, test.target)):.3f} | {float(pearson(u, test.target)):.3f} | {paper} |"
        )
    return "\n".join(lines), outs


def budget_table() -> str:
    lines = ["| net | hidden | genes | generations | wall time (min) | generations/s |",
             "|---|---|---:|---:|---:|---:|"]  # fmt: skip
    for net, h in product(("pd", "i"), HIDDEN_TYPES):
        for d in run_dirs(net, h):
            with (d / "log.csv").open() as f:
                last = list(csv.DictReader(f))[-1]
            g, sec = int(last["generation"]), float(last["elapsed_s"])
            cf = ControllerFile.load(d / f"snn_{net}_{h}.json")
            seed = cf.provenance["seed"]
            lines.append(f"| {net.upper()} | {HIDDEN_NAMES[h]} (seed {seed}) | {cf.spec.size:,} "
                         f"| {g:,} | {sec / 60:.1f} | {g / sec:.1f} |")  # fmt: skip
    lines.append("\nSeed 0 for every net; seeds 1-2 for the paper's pair (PD LIF, I IWTA-LIF). "
                 "Wall times include the other jobs that shared the machine (tests, other "
                 "training runs), so generations/s are lower bounds.")  # fmt: skip
    return "\n".join(lines)


def choice_table() -> str:
    """Test loss after 3,000 generations per (covariance, bounds), seeds 0-2."""
    lines = ["| covariance | bounds | test loss, seeds 0/1/2 | median | s/1000 generations |",
             "|---|---|---|---:|---:|"]  # fmt: skip
    for cov, bnd in (("full", "clip"), ("separable", "clip"), ("separable", "resample")):
        losses, rates = [], []
        for seed in range(3):
            path = ROOT / "runs" / "choices" / f"{cov}_{bnd}_s{seed}" / "log.csv"
            if not path.exists():
                continue
            with path.open() as f:
                rows = list(csv.DictReader(f))
            losses.append(float(rows[-1]["best_test"]))
            rates.append(1000 * float(rows[-1]["elapsed_s"]) / int(rows[-1]["generation"]))
        if losses:
            lines.append(f"| {cov} | {bnd} | {' / '.join(f'{x:.3f}' for x in losses)} | "
                         f"{np.median(losses):.3f} | {np.median(rates):.0f} |")  # fmt: skip
    return "\n".join(lines)


def moving_average(x: np.ndarray, w: int = 5) -> np.ndarray:
    return np.convolve(x, np.ones(w) / w, mode="same")


def _finish(fig, ax, path: Path, xlabel: str, title: str) -> Path:
    """Common labels, grid and legend of the command plots; save and close."""
    import matplotlib.pyplot as plt

    ax.set_xlabel(xlabel)
    ax.set_ylabel("command (V)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_pd_step(data: Dataset, outs: dict[str, np.ndarray], path: Path) -> Path:
    """Paper Fig. 6 style: one step of the test set, target, P-only and each SNN."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    e = data.test[0].error
    k = int(np.argmax(np.abs(np.diff(e)))) + 1  # the largest setpoint step
    sl = slice(max(0, k - 20), min(e.size, k + 200))
    t = (np.arange(e.size)[sl] - k) * data.dt
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(t, data.test[0].target[sl], "r-", lw=2, label="target (PD)")
    ax.plot(t, np.clip(REFERENCE_GAINS.kp * e[sl], -3.3, 3.3), "r--", lw=1.2, label="P only")
    for i, (h, u) in enumerate(outs.items()):
        ax.plot(t, moving_average(u)[sl], f"C{i}", lw=1.2, label=f"{HIDDEN_NAMES[h]} (moving avg.)")
    return _finish(fig, ax, path, "time from the step (s)", "PD nets on the test set: one step")


def plot_i(data: Dataset, outs: dict[str, np.ndarray], path: Path) -> Path:
    """Paper Fig. 7 style: integral nets against the integral target over the test set."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(data.test[0].error.size) * data.dt
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(t, data.test[0].target, "r-", lw=2, label="target (integral term)")
    for i, (h, u) in enumerate(outs.items()):
        ax.plot(t, moving_average(u, 9), f"C{i}", lw=1.0, label=f"{HIDDEN_NAMES[h]} (moving avg.)")
    return _finish(fig, ax, path, "time (s)",
                   "Integral nets on the test set (bias redrawn at every step)")  # fmt: skip


def pair_table(seeds: tuple[int, ...]) -> tuple[str, tuple[str, str]]:
    """Every PD net x integral net as snn_full on the default negatively buoyant blimp."""
    params = load_blimp_params(buoyancy="negative")
    pid_rows = [ev.summary_row(ev.fly(build_controller("pid"), params, s)) for s in seeds]
    pid_over = np.nanmean([max(r["up_overshoot_m"], r["down_overshoot_m"]) for r in pid_rows])
    lines = [
        "| PD net | integral net | steady-state error (cm) | max overshoot (cm) | "
        "within goals |",
        "|---|---|---:|---:|---|",
    ]
    best, best_key = None, None
    for hp, hi in product(HIDDEN_TYPES, HIDDEN_TYPES):
        if not (net_file("pd", hp).exists() and net_file("i", hi).exists()):
            continue
        rows = [
            ev.summary_row(ev.fly(build_controller(
                "snn_full", pd_file=net_file("pd", hp), i_file=net_file("i", hi)), params, s))
            for s in seeds
        ]  # fmt: skip
        ss = float(np.nanmean([r["steps_ss_error_m"] for r in rows]))
        over = float(np.nanmean([max(r["up_overshoot_m"], r["down_overshoot_m"]) for r in rows]))
        ok = ss <= 0.03 and over <= 1.5 * pid_over
        lines.append(
            f"| {HIDDEN_NAMES[hp]} | {HIDDEN_NAMES[hi]} | {100 * ss:.1f} | {100 * over:.1f} | "
            f"{'yes' if ok else 'no'} |"
        )
        score = ss + max(0.0, over - 1.5 * pid_over)
        if best is None or score < best:
            best, best_key = score, (hp, hi)
    lines.append(f"\nPID on the same runs: max overshoot {100 * pid_over:.1f} cm.")
    return "\n".join(lines), best_key


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--ship", action="store_true", help="copy the trained nets into params/")
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args(argv)
    IMG.mkdir(parents=True, exist_ok=True)
    seeds = tuple(range(args.seeds))
    parts = ["## Training budget (this machine, 2 cores)", "", budget_table(), ""]
    if (ROOT / "runs" / "choices").exists():
        parts += ["## Covariance and bound handling (PD-LIF)", "", choice_table(), ""]
    pd_data, i_data = Dataset.load(DATA / "pd"), Dataset.load(DATA / "i")
    pd_table, pd_outs = loss_table("pd", pd_data)
    i_table, i_outs = loss_table("i", i_data)
    plot_pd_step(pd_data, pd_outs, IMG / "pd_step.png")
    plot_i(i_data, i_outs, IMG / "i_test.png")
    parts += ["## PD nets (Table II)", "", pd_table, "", "![PD step](img/pd_step.png)", ""]
    parts += ["## Integral nets", "", i_table, "", "![integral nets](img/i_test.png)", ""]
    parts += ["## Seeds (the paper's pair)", "", seed_table(), ""]
    pairs, best = pair_table(seeds)
    parts += ["## Choosing the pair for snn_full", "", pairs, "",
              f"Best pair by these runs: PD {HIDDEN_NAMES[best[0]]}, "
              f"integral {HIDDEN_NAMES[best[1]]}.", ""]  # fmt: skip
    if args.ship:
        for net, h in product(("pd", "i"), HIDDEN_TYPES):
            if net_file(net, h).exists():
                shutil.copyfile(net_file(net, h), ROOT / "params" / f"snn_{net}_{h}.json")
    modes = ["pid", "pd", "pd_snn_i", "snn_full"]

    def factory(m):  # the shipped defaults (blimp_snn_core.controllers.DEFAULT_*_FILE)
        return lambda: build_controller(m)

    rows = ev.validate({m: factory(m) for m in modes}, seeds=seeds)
    parts += ["## Closed-loop validation (shipped defaults)", "",
              f"`snn_full` = PD net `{DEFAULT_PD_FILE}` + integral net `{DEFAULT_I_FILE}`; "
              f"`pd_snn_i` = reference PD + `{DEFAULT_I_FILE}`.", "",
              "Negatively buoyant blimp, 0.5 -> 1.0 -> 1.5 -> 1.0 -> 0.5 m held 70 s, "
              f"mean over seeds {list(seeds)}; figures from the true altitude.", "",
              ev.default_table(rows), "", "### On variations of the blimp", "",
              ev.spread_table(rows), "", "![closed loop](img/closed_loop.png)", ""]  # fmt: skip
    base = load_blimp_params(buoyancy="negative")
    ev.plot_runs({m: ev.fly(factory(m)(), base, 0) for m in modes}, IMG / "closed_loop.png",
                 "shipped controllers, negatively buoyant blimp, seed 0")  # fmt: skip
    doc = ROOT / "docs" / "training.md"
    text = doc.read_text()
    head, rest = text.split("<!-- results:start -->", 1)
    tail = rest.split("<!-- results:end -->", 1)[1]
    body = "\n".join(parts)
    doc.write_text(f"{head}<!-- results:start -->\n{body}\n<!-- results:end -->{tail}")
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
