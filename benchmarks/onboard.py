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


PREVIOUS = Path(__file__).resolve().parent.parent / "docs" / "training_runs" / "evolve_d6_fz_s44"
"""Run 44's pair, the snn_full shipped before run 47: its integral net is rate-coded
(R-LIF/pair), the shipped one level-coded (R-LIF/full), so the two show what full
connectivity costs per step."""


def bench(steps: int = 20000) -> list[tuple[str, np.ndarray, str]]:
    """Each mode with its shipped files (random in-bounds nets where a file is missing),
    the PID first as the same-run baseline."""
    errors = np.random.default_rng(1).normal(0, 0.4, steps)
    with tempfile.TemporaryDirectory() as tmp:
        slots = (("snn_pd", "pd"), ("pd_snn_i", "i"), ("snn_full", "pd"), ("snn_full", "i"))
        files = {(m, k): default_file(k, m) for m, k in slots}
        if not all(f.exists() for f in files.values()):
            pd_rand, i_rand = _nets(Path(tmp))
            files = {(m, k): pd_rand if k == "pd" else i_rand for m, k in slots}
        ctls = {
            "pid": build_controller("pid"),
            "snn_pd": build_controller("snn_pd", pd_file=files["snn_pd", "pd"]),
            "pd_snn_i": build_controller("pd_snn_i", i_file=files["pd_snn_i", "i"]),
            "snn_full": build_controller(
                "snn_full", pd_file=files["snn_full", "pd"], i_file=files["snn_full", "i"]
            ),
        }
        if (PREVIOUS / "snn_pd_lif.json").exists():
            ctls["run 44"] = build_controller("snn_full", pd_file=PREVIOUS / "snn_pd_lif.json",
                                              i_file=PREVIOUS / "snn_i_rlif.json")  # fmt: skip
    note = {"snn_full": f"PD net {files['snn_full', 'pd'].name} + integral net "
                        f"{files['snn_full', 'i'].name}",
            "run 44": "the previous snn_full (rate-coded integral net)"}  # fmt: skip
    rows = []
    for _ in range(2):  # two interleaved rounds: the second is reported (warm caches)
        rows = []
        for name, ctl in ctls.items():
            latencies(ctl, errors[:1000])  # warm-up
            rows.append((name, latencies(ctl, errors), note.get(name, "")))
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
    for name, _, text in rows:
        if text:
            lines.append(f"{name} = {text}.")
    return "\n".join(lines)
