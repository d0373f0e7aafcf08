"""The ROS closed loop in lockstep, as fast as it answers: speed, and each node's CPU a tick.

    .venv/bin/python benchmarks/ros_sim.py [--mode pid|snn_full] [--rounds 3] [--hold 70]
        [--variants recorded,no-record]

Each round runs ``blimp-snn sim --lockstep --speed 0`` once per variant (recorded: the
recorder writes the MCAP, as a user's run does; ``no-record``: the same loop without it,
the baseline), variants alternating so that both see the same machine load. The
user+system CPU of every node process and of ``blimp-snn`` itself (the conductor) is read
from /proc as the run prints "flying" and as it prints its last progress line, so the
window leaves start-up, the recorder's finish and the scoring out, and nothing polls
during the flight.

Printed per variant (medians over rounds): the speed (simulated s per wall s, from the
window), each node's CPU per control tick (ms), the cores the loop used, and the ceiling
the CPU sets, ``cores / CPU per tick`` ticks a wall second: the loop is a chain (clock ->
controller -> motor -> sim), so it reaches that ceiling only when every core is busy all
the time. With the recorded variant, also the step figures (mean overshoot and rise of the
steps), which lockstep keeps the same at any speed, and the lockstep timeouts the sim
warned of. Linux only (/proc).
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros_latency import cpu_s

from blimp_snn_core.controllers import MODES
from blimp_snn_ros.graph.loop import DEFAULT_LEVELS as LEVELS
from blimp_snn_ros.graph.loop import DT_S

ROOT = Path(__file__).resolve().parent.parent


def _children(pid: int) -> dict[int, str]:
    """Direct children of ``pid``: {pid: console script name} (the node processes)."""
    out: dict[int, str] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            if int(stat[1]) != pid:
                continue
            argv = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
        except (OSError, IndexError, ValueError):
            continue
        script = next((a for a in argv[1:2] if a), argv[0])
        out[int(entry)] = Path(script.decode(errors="replace")).name
    return out


def _snapshot(pid: int) -> dict[int, tuple[str, float]]:
    """CPU s of the conductor (``pid``, the ``blimp-snn`` process) and of each node."""
    procs = {pid: "conductor", **_children(pid)}
    out = {}
    for p, name in procs.items():
        try:
            out[p] = (name, cpu_s(p))
        except (OSError, IndexError, ValueError):
            pass  # (gone between the listing and the read)
    return out


def fly(mode: str, hold_s: float, record: bool, seed: int, out: Path) -> dict:
    """One lockstep run: CPU s of each process over the flying window, its wall s, figures.

    The window runs from the "flying" line to the fifth progress line (the loop reports
    each fifth of the flight); both CPU snapshots are taken as the line is read, so the
    window is the same for CPU and wall time and nothing polls in between.
    """
    argv = [str(ROOT / ".venv/bin/blimp-snn"), "sim", "--mode", mode, "--lockstep",
            "--speed", "0", "--hold", f"{hold_s:g}", "--seed", str(seed),
            "--out", str(out)]  # fmt: skip
    if not record:
        argv.append("--no-record")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip
    lines: list[str] = []
    marks: dict[str, tuple[float, dict]] = {}
    progress = 0
    for line in proc.stdout:  # type: ignore[union-attr]
        lines.append(line)
        if "flying" in line and "start" not in marks:
            marks["start"] = (time.monotonic(), _snapshot(proc.pid))
        elif line.lstrip().startswith("t =") and " of " in line:
            progress += 1
            if progress == 5:
                marks["end"] = (time.monotonic(), _snapshot(proc.pid))
    proc.wait()
    text = "".join(lines)
    if "start" not in marks or "end" not in marks:
        raise RuntimeError(f"blimp-snn sim did not fly (code {proc.returncode}):\n"
                           f"{text[-2000:]}")  # fmt: skip
    (t0, first), (t1, last) = marks["start"], marks["end"]
    cpu: dict[str, float] = {}
    for pid, (name, c1) in last.items():
        c0 = first[pid][1] if pid in first else 0.0
        cpu[name] = cpu.get(name, 0.0) + c1 - c0
    figures = re.search(r"mean steps\s+n=\d+\s+([\d.]+)\s+([\d.]+)", text)
    sim_log = out / "sim.log"
    counts = re.findall(r"\((\d+) timeouts\)", sim_log.read_text()) if sim_log.exists() else []
    return {"wall": t1 - t0, "cpu": cpu, "ticks": hold_s * len(LEVELS) / DT_S,
            "rise": float(figures[1]) if figures else float("nan"),
            "overshoot": float(figures[2]) if figures else float("nan"),
            "timeouts": max(map(int, counts), default=0), "code": proc.returncode}  # fmt: skip


def report(runs: dict[str, list[dict]], hold_s: float) -> str:
    cores = len(os.sched_getaffinity(0))
    sim_s = hold_s * len(LEVELS)
    rows = [f"lockstep as fast as possible, {sim_s:g} s simulated a run, medians over "
            f"{max(len(r) for r in runs.values())} rounds, {cores} cores"]  # fmt: skip
    speeds = {}
    for variant, rs in runs.items():
        speed = statistics.median(sim_s / r["wall"] for r in rs)
        speeds[variant] = speed
        per_tick = {n: statistics.median(1e3 * r["cpu"].get(n, 0.0) / r["ticks"] for r in rs)
                    for n in sorted({n for r in rs for n in r["cpu"]})}  # fmt: skip
        total = sum(per_tick.values())
        used = statistics.median(sum(r["cpu"].values()) / r["wall"] for r in rs)
        ceiling = cores * 1e3 / total * DT_S if total else float("nan")
        rows.append("")
        rows.append(f"{variant}: {speed:.1f}x real time (runs "
                    + ", ".join(f"{sim_s / r['wall']:.1f}" for r in rs)
                    + f"); {used:.2f} of {cores} cores busy")
        rows.append("  CPU a tick, ms: " + ", ".join(f"{n} {v:.2f}" for n, v in
                                                     sorted(per_tick.items(),
                                                            key=lambda kv: -kv[1]))
                    + f"; all {total:.2f}")  # fmt: skip
        rows.append(f"  ceiling at every core busy: {ceiling:.1f}x")
        if any(r["overshoot"] == r["overshoot"] for r in rs):
            rows.append("  mean step overshoot " + ", ".join(f"{r['overshoot']:.1f}" for r in rs)
                        + " cm, rise " + ", ".join(f"{r['rise']:.1f}" for r in rs)
                        + " s; lockstep timeouts " + ", ".join(
                            str(r["timeouts"]) for r in rs)
                        + "; exit codes " + ", ".join(str(r["code"]) for r in rs))  # fmt: skip
    if "recorded" in speeds and "no-record" in speeds:
        rows.append("")
        rows.append(f"recorded / no-record: {speeds['recorded'] / speeds['no-record']:.2f}")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mode", default="pid", choices=MODES)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--hold", type=float, default=70.0, help="s each setpoint is held")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", default="recorded,no-record")
    args = ap.parse_args(argv)
    if not Path("/proc/self/stat").exists():
        print("ros_sim.py reads /proc: Linux only", file=sys.stderr)
        return 2
    variants = [v for v in args.variants.split(",") if v]
    bad = set(variants) - {"recorded", "no-record"}
    if bad:
        ap.error(f"unknown variant(s) {', '.join(sorted(bad))}; use recorded, no-record")
    runs: dict[str, list[dict]] = {v: [] for v in variants}
    with tempfile.TemporaryDirectory(prefix="ros_sim_") as tmp:
        for k in range(args.rounds):
            for v in variants:
                out = Path(tmp) / f"{v}-{k}"
                try:
                    run = fly(args.mode, args.hold, v == "recorded", args.seed, out)
                except RuntimeError as exc:  # (keep the rounds that ran)
                    print(f"round {k + 1} {v}: failed: {exc}", flush=True)
                    continue
                runs[v].append(run)
                print(f"round {k + 1} {v}: {args.hold * len(LEVELS) / run['wall']:.1f}x",
                      flush=True)  # fmt: skip
    runs = {v: rs for v, rs in runs.items() if rs}
    if not runs:
        print("no run flew", file=sys.stderr)
        return 1
    print()
    print(report(runs, args.hold))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
