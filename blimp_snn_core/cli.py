"""``blimp-snn`` console entry point: one argparse subcommand per job.

Subcommands register in :data:`SUBCOMMANDS` (name -> (help, add_arguments, run)); each
``run`` imports what it needs, so ``blimp-snn --help`` stays fast. Errors the project
raises on purpose (:class:`BlimpSnnError`) print one line to stderr and exit with 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from blimp_snn_core import evaluation as _eval
from blimp_snn_core.errors import BlimpSnnError, ConfigError
from blimp_snn_core.training import commands as _training

EXIT_USAGE = 2


def _float_list(text: str) -> list[float]:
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


def _add_sim(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=("pid", "pd"), default="pid", help="reference controller")
    p.add_argument(
        "--buoyancy", choices=("negative", "neutral"), default="negative", help="blimp preset"
    )
    p.add_argument(
        "--steps", type=_float_list, default=None, help="setpoints, m (default 0.5,1.0,1.5,1.0,0.5)"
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


def _run_sim(args: argparse.Namespace) -> int:
    """Fly the reference PID (or PD) on the simulated blimp; print the step metrics."""
    from blimp_snn_core.closed_loop import run_closed_loop
    from blimp_snn_core.metrics import format_table, result_metrics
    from blimp_snn_core.pid import PD, PID, load_pid_gains
    from blimp_snn_core.plants import Blimp, load_blimp_params
    from blimp_snn_core.schedule import PAPER_LEVELS_M, step_schedule

    if args.hold <= 0:
        raise ConfigError("--hold", None, f"must be > 0 s, got {args.hold}")
    gains = load_pid_gains()
    controller = PID(gains) if args.mode == "pid" else PD(gains)
    params = load_blimp_params(args.params, buoyancy=args.buoyancy)
    plant = Blimp(params, dt=gains.dt, seed=args.seed)
    levels = args.steps if args.steps is not None else list(PAPER_LEVELS_M)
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


def _add_inspect(p: argparse.ArgumentParser) -> None:
    p.add_argument("net", metavar="NET.json", help="controller file (a PD or an integral net)")
    p.add_argument("--json", default=None, metavar="OUT.json", help="write the full report")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="plot held map, ramp, pulse")


def _run_inspect(args: argparse.Namespace) -> int:
    """Open-loop behaviour checks of one net; 0 when every required check passes, else 1."""
    import json
    from pathlib import Path

    from blimp_snn_core.behaviour import format_report, inspect_file, plot_report

    report = inspect_file(args.net)
    print(format_report(report))
    try:
        if args.json:
            Path(args.json).write_text(json.dumps(report.to_dict(), indent=1) + "\n")
            print(f"report: {args.json}")
        if args.plot:
            print(f"plot: {plot_report(report, args.plot)}")
    except OSError as exc:
        raise ConfigError(
            str(exc.filename or args.json), None, f"cannot write ({exc.strerror})"
        ) from None
    return 0 if report.passed else 1


SUBCOMMANDS: dict[
    str,
    tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]],
] = {
    "sim": (  # the ROS 2 closed loop (blimp_snn_ros.loop); --core keeps the in-process loop
        "fly the simulated blimp over ROS 2 (--core: the core closed loop alone)",
        lambda p: __import__("blimp_snn_ros.sim_cli").sim_cli.add_arguments(p, _add_sim),
        lambda a: __import__("blimp_snn_ros.sim_cli").sim_cli.run(a, _run_sim),
    ),
    "dataset": ("build a PD or I training dataset", _training.add_dataset, _training.run_dataset),
    "train": ("evolve one SNN with CMA-ES", _training.add_train, _training.run_train),
    "sweep": ("many training sessions on Ray", _training.add_sweep, _training.run_sweep),
    "validate": (
        "fly controllers on the blimp and its variations",
        _eval.add_validate,
        _eval.run_validate,
    ),
    "inspect": (
        "open-loop behaviour checks of a net: held errors, ramp, pulse memory, spikes",
        _add_inspect,
        _run_inspect,
    ),
    "analyze": (  # MCAP runs -> figures, plots, open-loop re-evaluation (blimp_snn_ros.analyze)
        "step-response figures and plots of recorded MCAP runs (--evaluate: re-run a controller)",
        lambda p: __import__("blimp_snn_ros.analyze").analyze.add_arguments(p),
        lambda a: __import__("blimp_snn_ros.analyze").analyze.run(a),
    ),
    "check": (  # pass/fail a run against params/scenario.yaml (blimp_snn_ros.check); compose's
        "pass or fail a recorded run against the scenario's thresholds (--live: conduct it)",
        lambda p: __import__("blimp_snn_ros.check").check.add_arguments(p),
        lambda a: __import__("blimp_snn_ros.check").check.run(a),
    ),
    "replay": (  # republish an MCAP run over ROS 2 with /clock (blimp_snn_ros.replay)
        "republish a recorded MCAP run over ROS 2 with its timing and /clock",
        lambda p: __import__("blimp_snn_ros.replay").replay.add_arguments(p),
        lambda a: __import__("blimp_snn_ros.replay").replay.run(a),
    ),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="blimp-snn", description="Evolved spiking-network altitude control for a blimp."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_text, add_arguments, run) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        add_arguments(p)
        p.set_defaults(run=run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default: sys.argv[1:]) and run the subcommand; return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse printed its message; keep main() returning codes
        return int(exc.code) if isinstance(exc.code, int) else EXIT_USAGE
    try:
        return int(args.run(args))
    except BlimpSnnError as exc:
        print(f"blimp-snn {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
