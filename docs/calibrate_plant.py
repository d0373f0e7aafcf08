"""Calibrate the simulated blimp: fly the reference controllers, print the paper's figures.

Runs the reference PID (Kp 9, Ki 0.75, Kd 14 motor units, 10 Hz) on the negatively
buoyant blimp and the reference PD on the neutral one, both over 0.5 / 1.0 / 1.5 / 1.0 /
0.5 m held 70 s, for several seeds, and prints the mean figures beside the paper's
real-blimp results (PID overshoot 14 cm up, 20 cm down; PD oscillation about +-6 cm).

    .venv/bin/python docs/calibrate_plant.py                    # shipped params/blimp.yaml
    .venv/bin/python docs/calibrate_plant.py --set actuator.servo_reversal_time_s=1.0
    .venv/bin/python docs/calibrate_plant.py --seeds 10 --set dynamics.added_mass_kg=0.1

``--set section.field=value`` changes one constant (repeatable); ``buoyancy.negative=-3``
sets a preset's net buoyancy in grams. Serial, one core; about 0.1 s per seed.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from blimp_snn_core.closed_loop import run_closed_loop
from blimp_snn_core.metrics import result_metrics, summarize
from blimp_snn_core.pid import PD, PID, load_pid_gains
from blimp_snn_core.plants import Blimp, BlimpParams, load_blimp_params
from blimp_snn_core.schedule import step_schedule


def with_overrides(params: BlimpParams, overrides: list[tuple[str, str, float]]) -> BlimpParams:
    """Apply ``section.field=value`` overrides (buoyancy.<preset> only to its own preset)."""
    for section, name, value in overrides:
        if section == "buoyancy":
            if name == params.buoyancy:
                dyn = dataclasses.replace(params.dynamics, net_buoyancy_g=value)
                params = dataclasses.replace(params, dynamics=dyn)
            continue
        part = dataclasses.replace(getattr(params, section), **{name: value})
        params = dataclasses.replace(params, **{section: part})
    return params


def figures(mode: str, buoyancy: str, overrides, seeds: int) -> dict[str, float]:
    """Mean figures over ``seeds`` runs of the PID ('pid') or PD ('pd')."""
    gains = load_pid_gains()
    params = with_overrides(load_blimp_params(None, buoyancy), overrides)
    schedule = step_schedule()
    rows = []
    for seed in range(seeds):
        controller = PID(gains) if mode == "pid" else PD(gains)
        result = run_closed_loop(controller, Blimp(params, seed=seed), schedule)
        s = summarize(result_metrics(result))
        rows.append(
            {
                "up_overshoot_cm": 100 * s["up"]["overshoot_m"],
                "down_overshoot_cm": 100 * s["down"]["overshoot_m"],
                "up_settling_s": s["up"]["settling_time_s"],
                "down_settling_s": s["down"]["settling_time_s"],
                "rise_s": s["steps"]["rise_time_s"],
                "ss_error_cm": 100 * s["steps"]["ss_error_m"],
                "oscillation_cm": 100 * s["steps"]["oscillation_m"],
                "effort_v": s["steps"]["effort_v"],
            }
        )
    out = {}
    for key in rows[0]:
        vals = [r[key] for r in rows if not math.isnan(r[key])]
        out[key] = float(np.mean(vals)) if vals else math.nan
        out[key + "_sd"] = float(np.std(vals)) if vals else math.nan
        out[key + "_n"] = len(vals)
    return out


def parse_override(text: str) -> tuple[str, str, float]:
    try:
        key, value = text.split("=", 1)
        section, name = key.split(".", 1)
        return section, name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected section.field=number, got {text!r}") from None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="runs per configuration")
    ap.add_argument("--set", type=parse_override, action="append", default=[], dest="overrides")
    args = ap.parse_args()
    pid = figures("pid", "negative", args.overrides, args.seeds)
    pd = figures("pd", "neutral", args.overrides, args.seeds)

    def show(d: dict[str, float], key: str, unit: str) -> str:
        n = f", settled in {d[key + '_n']}/{args.seeds}" if "settling" in key else ""
        return f"{d[key]:6.1f} {unit} (sd {d[key + '_sd']:.1f}{n})"

    print(f"overrides: {args.overrides or 'none'}; {args.seeds} seeds; true altitude")
    print("PID, negative buoyancy                    model                  paper")
    print(f"  overshoot on up steps      {show(pid, 'up_overshoot_cm', 'cm'):<28} 14 cm")
    print(f"  overshoot on down steps    {show(pid, 'down_overshoot_cm', 'cm'):<28} 20 cm")
    print(f"  settling (+-5 cm), up      {show(pid, 'up_settling_s', 's'):<28}")
    print(f"  settling (+-5 cm), down    {show(pid, 'down_settling_s', 's'):<28}")
    print(f"  rise time 10-90 %          {show(pid, 'rise_s', 's'):<28}")
    print(f"  steady-state mean |e|      {show(pid, 'ss_error_cm', 'cm'):<28}")
    print(f"  oscillation (last 10 s)    {show(pid, 'oscillation_cm', 'cm'):<28}")
    print(f"  mean |u|                   {show(pid, 'effort_v', 'V'):<28}")
    print("PD, neutral buoyancy")
    print(f"  oscillation (last 10 s)    {show(pd, 'oscillation_cm', 'cm'):<28} +-6 cm")
    print(f"  steady-state mean |e|      {show(pd, 'ss_error_cm', 'cm'):<28}")
    print(
        f"  overshoot up / down        {pd['up_overshoot_cm']:.1f} / "
        f"{pd['down_overshoot_cm']:.1f} cm"
    )


if __name__ == "__main__":
    main()
