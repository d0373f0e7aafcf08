"""Sweeps: many training sessions as Ray tasks, and the paper's Table II summary.

Each session (net, hidden type, seed) is one Ray task writing into its own folder, so a
sweep is resumable: a finished session is skipped, an interrupted one resumes from its
checkpoint. Ray is local by default (``ray.init(num_cpus=...)``) or a cluster by address.
Each task runs numba single-threaded, so Ray's CPU count is the parallelism.
"""

from __future__ import annotations

import csv
import json
import statistics
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.spec import HIDDEN_NAMES
from blimp_snn_core.training.trainer import TrainConfig, config_diff


def session_dir(out: Path, cfg: TrainConfig) -> Path:
    """The session's folder; a float32 or compiled-step session gets its own
    (``..._float32``, ``..._compiled``, ``..._float32_compiled``), so the variants of one
    (net, hidden, seed) can sit side by side in one sweep folder."""
    tag = "" if cfg.precision == "float64" else f"_{cfg.precision}"
    tag += "" if cfg.cma_step == "evotorch" else f"_{cfg.cma_step}"
    return out / "runs" / f"{cfg.net}_{cfg.hidden}_{cfg.connectivity}_s{cfg.seed:03d}{tag}"


def train_session(cfg_dict: dict[str, Any], data_dir: str, out_dir: str) -> dict[str, Any]:
    """Run (or resume, or skip when finished) one training session; return its summary."""
    import numba

    from blimp_snn_core.dataset import Dataset
    from blimp_snn_core.population.numba_backend import prefer_workqueue
    from blimp_snn_core.training.trainer import Trainer

    prefer_workqueue()  # (setting the thread count starts numba's pool: choose its layer first)
    numba.set_num_threads(1)
    cfg = TrainConfig(**cfg_dict)
    out = Path(out_dir)
    done = out / "result.json"
    if done.exists():
        result = json.loads(done.read_text())
        ident = {k: v for k, v in asdict(cfg).items() if k != "generations"}
        diff = config_diff({k: result[k] for k in ident if k in result}, ident,
                           TrainConfig.ADDED_FIELDS)  # fmt: skip
        if diff:  # (another config's finished session: never report it as this one's)
            raise ConfigError(str(done), diff[0], "is another config's finished session")
        if result.get("generations") == cfg.generations:
            return result
    trainer = Trainer(cfg, Dataset.load(data_dir), out)
    if trainer.checkpoint_path.exists():
        for note in trainer.resume():  # (a damaged log.csv: the session still continues)
            print(f"warning: {out}: {note}", file=sys.stderr)
    finished = trainer.run(progress=False)
    result = {
        **asdict(cfg),
        "test_loss": trainer.best_test,
        "best_generation": trainer.best_generation,
        "finished": finished,
        "controller": str(out / f"snn_{cfg.net}_{cfg.hidden}.json"),
    }
    if finished:
        done.write_text(json.dumps(result, indent=1) + "\n")
    return result


def run_sweep(
    configs: list[TrainConfig],
    data_dirs: dict[str, Path],
    out: Path,
    *,
    address: str | None = None,
    num_cpus: int | None = None,
) -> list[dict[str, Any]]:
    """Run every config as a Ray task; write the summary table; return per-session results."""
    import ray

    if address:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    else:
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1)(train_session)
        refs = [
            task.remote(asdict(c), str(data_dirs[c.net]), str(session_dir(out, c))) for c in configs
        ]
        results = ray.get(refs)
    finally:
        ray.shutdown()
    write_summary(results, out)
    return results


def summarize(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Best and median test loss over seeds per (net, hidden, connectivity)."""
    groups: dict[tuple[str, str, str], list[float]] = {}
    for r in results:
        groups.setdefault((r["net"], r["hidden"], r["connectivity"]), []).append(r["test_loss"])
    rows = []
    for (net, hidden, conn), losses in sorted(groups.items()):
        rows.append(
            {
                "net": net, "hidden": hidden, "connectivity": conn, "seeds": len(losses),
                "best": min(losses), "median": statistics.median(losses),
            }
        )  # fmt: skip
    return rows


PAPER_TABLE_II = {"lif": 0.68, "iwta": 0.74, "rlif": 0.74, "riwta": 0.73}
"""The paper's PD-net test losses (Table II)."""


def write_summary(results: list[dict[str, Any]], out: Path) -> tuple[Path, Path]:
    rows = summarize(results)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out / "summary.csv", out / "summary.md"
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["net"])
        w.writeheader()
        w.writerows(rows)
    lines = [
        "| net | hidden | connectivity | seeds | best test loss | median test loss | paper |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        paper = PAPER_TABLE_II.get(r["hidden"]) if r["net"] == "pd" else None
        lines.append(
            f"| {r['net'].upper()} | {HIDDEN_NAMES[r['hidden']]} | {r['connectivity']} | "
            f"{r['seeds']} | {r['best']:.3f} | {r['median']:.3f} | "
            f"{paper if paper is not None else '-'} |"
        )
    md_path.write_text("\n".join(lines) + "\n")
    return csv_path, md_path
