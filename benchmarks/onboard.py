"""Per-step latency of the numpy onboard controller, beside the PID in the same run."""

from __future__ import annotations

import tempfile
import time
import types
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


def fixed_work(calls: int = 21, size: int = 80):
    """A step of fixed work: ``calls`` in-place numpy adds on ``size`` floats, nothing
    input-dependent. Why: the host's own tail (interrupts, other tenants) for a job of the
    onboard step's length, so a p99 can be read as the controller's or the machine's."""
    a, b, add = np.zeros(size), np.ones(size), np.add

    def step(error: float) -> float:
        for _ in range(calls):
            add(a, b, a)
        return 0.0

    ctl = types.SimpleNamespace(step=step, reset=lambda: a.fill(0.0))
    return ctl


def bench(steps: int = 20000, replays: int = 5) -> list[tuple[str, np.ndarray, str]]:
    """Each mode with its shipped files (random in-bounds nets where a file is missing),
    the PID first as the same-run baseline, and a fixed-work step (:func:`fixed_work`) as
    the host's. Each controller runs the same ``steps`` errors ``replays`` times from a
    reset (the same spikes each time), modes interleaved: one row of (replays, steps)
    microseconds each."""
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
        for ctl in ctls.values():
            latencies(ctl, errors[:1000])  # warm-up
        # The fixed-work step sized to the snn_full step's median (21 adds ~5 us here),
        # each measured warm.
        probe, fixed = errors[:2000], fixed_work()
        latencies(fixed, probe)
        ratio = np.median(latencies(ctls["snn_full"], probe)) / np.median(
            latencies(fixed, probe))
        ctls["fixed"] = fixed_work(calls=max(1, round(21 * ratio)))
        latencies(ctls["fixed"], errors[:1000])
    note = {"snn_full": f"PD net {files['snn_full', 'pd'].name} + integral net "
                        f"{files['snn_full', 'i'].name}",
            "run 44": "the previous snn_full (rate-coded integral net)",
            "fixed": "numpy adds on 80 floats, as many as take snn_full's median, nothing "
                     "input-dependent: the host's tail for a job of that length"}  # fmt: skip
    times: dict[str, list[np.ndarray]] = {name: [] for name in ctls}
    for _ in range(replays):
        for name, ctl in ctls.items():
            ctl.reset()
            times[name].append(latencies(ctl, errors))
    return [(name, np.array(t), note.get(name, "")) for name, t in times.items()]


def figures(t: np.ndarray) -> dict[str, float]:
    """Median and p99 of (replays, steps) latencies, and two tests of where the tail comes
    from. ``median`` and ``p99`` are medians over the replays. ``own_p99`` is the p99 of
    each step's fastest replay: a step that is slow for its inputs (many spikes) is slow in
    every replay and keeps it high, while jitter that changes from replay to replay (the
    host's interruptions, and the caches they leave cold) drops out; where no step is slow
    for its inputs it is near the median (with 5 replays of independent jitter, about a
    single replay's p60), so it tells whether a tail is the inputs', not how large a quiet
    machine's p99 would be. ``repeats`` counts the steps in the slowest 1 % of at least two
    replays, beside ``chance``, the count expected if each replay's slowest 1 % fell at
    random (about 20 of 20,000 steps with 5 replays)."""
    t = np.atleast_2d(t)
    n_rep, n = t.shape
    slow = t > np.percentile(t, 99, axis=1, keepdims=True)
    q = slow.mean()
    chance = n * (1 - (1 - q) ** n_rep - n_rep * q * (1 - q) ** (n_rep - 1))
    return {"median": float(np.median(np.median(t, axis=1))),
            "p99": float(np.median(np.percentile(t, 99, axis=1))),
            "own_p99": float(np.percentile(t.min(axis=0), 99)),
            "repeats": int((slow.sum(axis=0) >= 2).sum()), "chance": float(chance)}  # fmt: skip


def report(rows: list[tuple[str, np.ndarray, str]]) -> str:
    f = {name: figures(t) for name, t, _ in rows}
    pid_median = f[rows[0][0]]["median"]
    replays, steps = np.atleast_2d(rows[0][1]).shape
    lines = [
        f"Onboard controller step (numpy), {steps} steps x {replays} replays; microseconds",
        f"{'mode':<10}{'median':>8}{'p99':>8}{'own p99':>9}{'repeats':>9}{'x pid':>8}",
    ]
    for name, _, _ in rows:
        g = f[name]
        rep = f"{g['repeats']}/{g['chance']:.0f}"
        lines.append(f"{name:<10}{g['median']:>8.1f}{g['p99']:>8.1f}{g['own_p99']:>9.1f}"
                     f"{rep:>9}{g['median'] / pid_median:>8.1f}")  # fmt: skip
    lines.append("median, p99: medians over the replays; own p99: p99 of each step's fastest"
                 " replay (near the median\nwhere no step is slow for its inputs); repeats: "
                 "steps in the slowest 1 % of 2 or more replays / the\nnumber expected by "
                 "chance (more: the tail is the inputs', about as many: it is jitter).")
    for name, _, text in rows:
        if text:
            lines.append(f"{name} = {text}.")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(bench()))
