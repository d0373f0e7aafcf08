"""Per-step latency of the numpy onboard controller, beside the PID in the same run."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from blimp_snn_core.controllers import build_controller, default_file
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.spec import NetSpec


def _nets(folder: Path, seed: int = 0) -> tuple[Path, Path]:
    """Random in-bounds nets: latency does not depend on trained values (dense numpy ops)."""
    rng = np.random.default_rng(seed)
    out = []
    for kind, hidden in (("pd", "lif"), ("i", "iwta")):
        spec = NetSpec.for_net(kind, hidden)
        out.append(ControllerFile(kind, spec, spec.random(rng)).save(folder / f"{kind}.json"))
    return out[0], out[1]


def latencies(ctl, errors: np.ndarray) -> np.ndarray:
    times = np.empty(len(errors))
    clock = time.perf_counter_ns
    for k, e in enumerate(errors.tolist()):
        t0 = clock()
        ctl.step(e)
        times[k] = clock() - t0
    return times / 1e3  # microseconds


def bench(steps: int = 20000) -> list[tuple[str, np.ndarray, str]]:
    errors = np.random.default_rng(1).normal(0, 0.4, steps)
    with tempfile.TemporaryDirectory() as tmp:
        shipped = default_file("pd"), default_file("i")
        pd_file, i_file = shipped if all(f.exists() for f in shipped) else _nets(Path(tmp))
        ctls = {
            "pid": build_controller("pid"),
            "snn_pd": build_controller("snn_pd", pd_file=pd_file),
            "pd_snn_i": build_controller("pd_snn_i", i_file=i_file),
            "snn_full": build_controller("snn_full", pd_file=pd_file, i_file=i_file),
        }
    rows = []
    for name, ctl in ctls.items():
        latencies(ctl, errors[:1000])  # warm-up
        rows.append((name, latencies(ctl, errors), ""))
    rows[-1] = (*rows[-1][:2], f"PD net {pd_file.name} + integral net {i_file.name}")
    return rows


def report(rows: list[tuple[str, np.ndarray, str]]) -> str:
    pid_median = float(np.median(rows[0][1]))
    lines = [
        f"Onboard controller step (numpy), {len(rows[0][1])} steps; microseconds",
        f"{'mode':<10}{'median':>8}{'p99':>8}{'x pid':>8}",
    ]
    for name, t, _ in rows:
        med = float(np.median(t))
        lines.append(
            f"{name:<10}{med:>8.1f}{np.percentile(t, 99):>8.1f}{med / pid_median:>8.1f}"
        )
    lines.append(f"snn_full = {rows[-1][2]}.")
    return "\n".join(lines)
