"""Closed-loop validation: controllers on the simulated blimp and on plausible variations of it.

A controller is only as good as its worst plausible blimp (docs/../BRIEF): every
controller is flown on the default negatively buoyant blimp and on variations (mass and
drag +-30 %, buoyancy from clearly negative to slightly positive, servo reversal 0.3-1.0 s,
lidar noise 3 cm, one extra sample of sensor delay), several noise seeds each, over the
paper's steps (0.5 -> 1.0 -> 1.5 -> 1.0 -> 0.5 m, 70 s each), and the spread is reported.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from blimp_snn_core.closed_loop import ClosedLoopResult, run_closed_loop
from blimp_snn_core.control import Controller
from blimp_snn_core.metrics import result_metrics, summarize
from blimp_snn_core.plants import Blimp, BlimpParams, load_blimp_params
from blimp_snn_core.schedule import PAPER_HOLD_S, PAPER_LEVELS_M, step_schedule


def _dyn(p: BlimpParams, **kw) -> BlimpParams:
    return dataclasses.replace(p, dynamics=dataclasses.replace(p.dynamics, **kw))


def _act(p: BlimpParams, **kw) -> BlimpParams:
    return dataclasses.replace(p, actuator=dataclasses.replace(p.actuator, **kw))


def _lid(p: BlimpParams, **kw) -> BlimpParams:
    return dataclasses.replace(p, lidar=dataclasses.replace(p.lidar, **kw))


def _drag(p: BlimpParams, f: float) -> BlimpParams:
    d = p.dynamics
    return _dyn(p, drag_linear_n_per_mps=d.drag_linear_n_per_mps * f,
                drag_quadratic_n_per_mps2=d.drag_quadratic_n_per_mps2 * f)  # fmt: skip


VARIANTS: dict[str, Callable[[BlimpParams], BlimpParams]] = {
    "default": lambda p: p,
    "mass -30%": lambda p: _dyn(p, mass_kg=p.dynamics.mass_kg * 0.7,
                                added_mass_kg=p.dynamics.added_mass_kg * 0.7),
    "mass +30%": lambda p: _dyn(p, mass_kg=p.dynamics.mass_kg * 1.3,
                                added_mass_kg=p.dynamics.added_mass_kg * 1.3),
    "drag -30%": lambda p: _drag(p, 0.7),
    "drag +30%": lambda p: _drag(p, 1.3),
    "buoyancy -10 g": lambda p: _dyn(p, net_buoyancy_g=-10.0),
    "buoyancy -2 g": lambda p: _dyn(p, net_buoyancy_g=-2.0),
    "buoyancy +1 g": lambda p: _dyn(p, net_buoyancy_g=1.0),
    "servo 0.3 s": lambda p: _act(p, servo_reversal_time_s=0.3),
    "servo 1.0 s": lambda p: _act(p, servo_reversal_time_s=1.0),
    "lidar noise 3 cm": lambda p: _lid(p, noise_sigma_m=0.03),
    "sensor delay +1": lambda p: _lid(p, delay_samples=p.lidar.delay_samples + 1),
}  # fmt: skip

FIGURES = ("rise_time_s", "overshoot_m", "ss_error_m", "oscillation_m")


def fly(
    controller: Controller, params: BlimpParams, seed: int, levels=PAPER_LEVELS_M,
    hold_s: float = PAPER_HOLD_S,
) -> ClosedLoopResult:  # fmt: skip
    """One run of the paper's step schedule, starting at rest at the first setpoint."""
    plant = Blimp(params, dt=controller.dt, seed=seed)
    return run_closed_loop(controller, plant, step_schedule(levels, hold_s, dt=controller.dt))


def summary_row(result: ClosedLoopResult) -> dict[str, float]:
    """Up/down overshoot, rise time, steady-state error and oscillation of one run."""
    s = summarize(result_metrics(result))
    row = {}
    for group in ("up", "down", "steps"):
        for fig in FIGURES:
            row[f"{group}_{fig}"] = s.get(group, {}).get(fig, math.nan)
    return row


def validate(
    controllers: dict[str, Callable[[], Controller]],
    *,
    variants: list[str] | None = None,
    seeds: tuple[int, ...] = (0, 1, 2),
    params: BlimpParams | None = None,
) -> list[dict[str, Any]]:
    """Fly every controller on every variant and seed; one row of figures per run."""
    base = params if params is not None else load_blimp_params(buoyancy="negative")
    rows = []
    for name, make in controllers.items():
        for v in variants or list(VARIANTS):
            p = VARIANTS[v](base)
            for seed in seeds:
                rows.append({"controller": name, "variant": v, "seed": seed,
                             **summary_row(fly(make(), p, seed))})  # fmt: skip
    return rows


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    vals = [r[key] for r in rows if not math.isnan(r[key])]
    return float(np.mean(vals)) if vals else math.nan


def default_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: each controller on the default blimp (mean over seeds)."""
    lines = [
        "| controller | overshoot up (cm) | overshoot down (cm) | rise time (s) | "
        "steady-state error (cm) | oscillation (+-cm) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name in dict.fromkeys(r["controller"] for r in rows):
        rs = [r for r in rows if r["controller"] == name and r["variant"] == "default"]
        lines.append(
            f"| {name} | {100 * _mean(rs, 'up_overshoot_m'):.1f} | "
            f"{100 * _mean(rs, 'down_overshoot_m'):.1f} | {_mean(rs, 'steps_rise_time_s'):.1f} | "
            f"{100 * _mean(rs, 'steps_ss_error_m'):.1f} | "
            f"{100 * _mean(rs, 'steps_oscillation_m'):.1f} |"
        )
    return "\n".join(lines)


def spread_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per controller, steady-state error and max overshoot on each variant."""
    names = list(dict.fromkeys(r["controller"] for r in rows))
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    head = "| variant | " + " | ".join(f"{n}: ss err / max overshoot (cm)" for n in names) + " |"
    lines = [head, "|---|" + "---:|" * len(names)]
    for v in variants:
        cells = []
        for n in names:
            rs = [r for r in rows if r["controller"] == n and r["variant"] == v]
            over = max(_mean(rs, "up_overshoot_m"), _mean(rs, "down_overshoot_m"))
            cells.append(f"{100 * _mean(rs, 'steps_ss_error_m'):.1f} / {100 * over:.1f}")
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_runs(results: dict[str, ClosedLoopResult], path: Path, title: str = "") -> Path:
    """Altitude of each controller on one blimp, setpoint dashed; command below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, axu) = plt.subplots(2, 1, figsize=(9, 6), sharex=True,
                                  gridspec_kw={"height_ratios": [2, 1]})  # fmt: skip
    first = next(iter(results.values()))
    ax.plot(first.t, first.reference, "k--", lw=1, label="setpoint")
    for i, (name, r) in enumerate(results.items()):
        ax.plot(r.t, r.altitude, f"C{i}", lw=1.2, label=name)
        axu.plot(r.t, r.command, f"C{i}", lw=0.7)
    ax.set_ylabel("altitude (m)")
    ax.legend(fontsize=8, ncol=3)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    axu.set_ylabel("command (V)")
    axu.set_xlabel("time (s)")
    axu.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def add_validate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pd-file", default=None, help="PD net (default: the shipped one)")
    p.add_argument("--i-file", default=None, help="integral net (default: the shipped one)")
    p.add_argument("--modes", default="pid,pd,pd_snn_i,snn_full")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--default-only", action="store_true", help="skip the blimp variations")
    p.add_argument("--out", type=Path, default=Path("runs/validation"))


def run_validate(args: argparse.Namespace) -> int:
    from blimp_snn_core.controllers import build_controller

    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    for m in modes:  # fail early, naming a bad mode or file
        build_controller(m, pd_file=args.pd_file, i_file=args.i_file)

    def factory(mode: str) -> Callable[[], Controller]:
        return lambda: build_controller(mode, pd_file=args.pd_file, i_file=args.i_file)

    ctl = {m: factory(m) for m in modes}
    variants = ["default"] if args.default_only else None
    rows = validate(ctl, variants=variants, seeds=tuple(range(args.seeds)))
    args.out.mkdir(parents=True, exist_ok=True)
    text = "## Default blimp\n\n" + default_table(rows) + "\n"
    if not args.default_only:
        text += "\n## Variations\n\n" + spread_table(rows) + "\n"
    (args.out / "validation.md").write_text(text)
    base = load_blimp_params(buoyancy="negative")
    runs = {m: fly(make(), base, 0) for m, make in ctl.items()}
    png = plot_runs(runs, args.out / "validation.png", "negatively buoyant blimp, seed 0")
    print(text)
    print(f"wrote {args.out / 'validation.md'} and {png}")
    return 0
