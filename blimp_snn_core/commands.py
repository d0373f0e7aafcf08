"""The core's own ``blimp-snn`` pieces: ``sim --core`` (the in-process closed loop) and ``inspect``.

Like :mod:`blimp_snn_core.training.commands` (dataset, train, sweep) and
:mod:`blimp_snn_core.evaluation` (validate), each subcommand is an ``add_*`` (arguments)
and a ``run_*`` (returns the exit code); ``blimp_snn_ros.cli`` lists them all in its one
subcommand table. Each ``run_*`` imports what it needs, so ``blimp-snn --help`` stays fast.
"""

from __future__ import annotations

import argparse
import math

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.plants.params import (
    START_FROM_STEPS,
    check_levels_in_room,
    check_start_altitude,
)


def float_list(text: str) -> list[float]:
    """Parse '0.5,1.0,1.5' into floats (argparse type)."""
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    return values


def add_sim(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=("pid", "pd"), default="pid", help="reference controller")
    p.add_argument(
        "--buoyancy", default=None, metavar="PRESET",
        help="a buoyancy preset of the blimp file (default: its buoyancy.default; the shipped "
        "file has negative, its default, and neutral)"
    )
    p.add_argument(
        "--steps", type=float_list, default=None, help="setpoints, m (default 0.5,1.0,1.5,1.0,0.5)"
    )
    p.add_argument("--hold", type=float, default=70.0, help="seconds each setpoint is held")
    p.add_argument(
        "--h0", type=float, default=None, help="start altitude, m (default: first setpoint)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor and air noise")
    p.add_argument(
        "--params", default=None, help="blimp parameter file (default params/blimp.yaml)"
    )
    p.add_argument(
        "--signal",
        choices=("altitude", "measured"),
        default="altitude",
        help="score the true altitude or the lidar reading",
    )


def run_sim(args: argparse.Namespace) -> int:
    """Fly the reference PID (or PD) on the simulated blimp; print the step metrics."""
    from blimp_snn_core.closed_loop import run_closed_loop
    from blimp_snn_core.metrics import format_table, result_metrics
    from blimp_snn_core.pid import PD, PID, load_pid_gains
    from blimp_snn_core.plants import Blimp, load_blimp_params
    from blimp_snn_core.schedule import MAX_HOLD_S, PAPER_LEVELS_M, step_schedule

    # argparse's float() takes "nan" and "inf", and `nan <= 0` is False: test what is wanted
    if not (math.isfinite(args.hold) and 0 < args.hold <= MAX_HOLD_S):
        raise ConfigError("--hold", None, f"must be in (0, {MAX_HOLD_S:g}] s, got {args.hold}")
    if args.h0 is not None and not math.isfinite(args.h0):
        raise ConfigError("--h0", None, f"must be a finite altitude, m, got {args.h0}")
    if args.seed < 0:  # numpy's generators take no negative seed
        raise ConfigError("--seed", None, f"must be >= 0, got {args.seed}")
    gains = load_pid_gains()
    controller = PID(gains) if args.mode == "pid" else PD(gains)
    params = load_blimp_params(args.params, buoyancy=args.buoyancy)
    levels = args.steps if args.steps is not None else list(PAPER_LEVELS_M)
    if args.h0 is not None:
        check_start_altitude(args.h0, params)
    else:
        check_start_altitude(levels[0], params, START_FROM_STEPS)
    check_levels_in_room(levels, params)
    plant = Blimp(params, dt=gains.dt, seed=args.seed)
    schedule = step_schedule(levels, args.hold, dt=gains.dt)
    result = run_closed_loop(controller, plant, schedule, h0=args.h0)
    print(
        f"{args.mode.upper()} on the {params.buoyancy} blimp, setpoints "
        f"{', '.join(f'{x:g}' for x in levels)} m held {args.hold:g} s, start at "
        f"{result.h0:.2f} m, seed {args.seed}; figures from the "
        + ("true altitude" if args.signal == "altitude" else "lidar reading")
    )
    print(format_table(result_metrics(result, signal=args.signal)))
    return 0


def add_inspect(p: argparse.ArgumentParser) -> None:
    p.add_argument("net", metavar="NET.json", help="controller file (a PD or an integral net)")
    p.add_argument("--json", default=None, metavar="OUT.json", help="write the full report")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="plot held map, ramp, pulse")


def run_inspect(args: argparse.Namespace) -> int:
    """Open-loop behaviour checks of one net; 0 when every required check passes, else 1."""
    from pathlib import Path

    from blimp_snn_core.behaviour import format_report, inspect_file, plot_report
    from blimp_snn_core.inputs import check_plot_path
    from blimp_snn_core.jsonable import dumps

    check_plot_path("--plot", args.plot)
    report = inspect_file(args.net)
    print(format_report(report))
    try:
        if args.json:
            Path(args.json).write_text(dumps(report.to_dict(), indent=1) + "\n")
            print(f"report: {args.json}")
        if args.plot:
            print(f"plot: {plot_report(report, args.plot)}")
    except OSError as exc:
        raise ConfigError(
            str(exc.filename or args.json), None, f"cannot write ({exc.strerror})"
        ) from None
    return 0 if report.passed else 1
