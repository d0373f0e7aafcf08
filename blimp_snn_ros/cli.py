"""``blimp-snn`` console entry point: one argparse subcommand per job, listed in one table.

This is the only module that assembles both layers: the core's commands (``dataset``,
``train``, ``sweep``, ``validate``, ``inspect``, ``analyze``: ROS-free) and the ROS ones
(``sim``, ``check``, ``replay``: they conduct node graphs). No module imports this one.

To add a subcommand, write its ``add_*(parser)`` and ``run_*(args) -> exit code`` next to
the code it runs and add one row to :data:`SUBCOMMANDS`. Each ``run`` imports what it
needs, so ``blimp-snn --help`` stays fast. Errors the project raises on purpose
(:class:`BlimpSnnError`) print one line to stderr and exit with 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from blimp_snn_core import commands as core
from blimp_snn_core import evaluation
from blimp_snn_core.errors import BlimpSnnError
from blimp_snn_core.records import analyze
from blimp_snn_core.training import commands as training
from blimp_snn_ros import startup
from blimp_snn_ros.graph import check, loop, replay

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
"""A command stopped by Ctrl-C (128 + SIGINT), as its own handling returns."""
OPTIONAL = {"torch": "torch (training)", "numba": "numba (compiled kernels)",
            "evotorch": "evotorch (CMA-ES)", "ray": "ray (sweeps)",
            "matplotlib": "matplotlib (plots)", "snntorch": "snntorch (the benchmark baseline)",
            "mcap": "mcap (recordings)", "mcap_ros2": "mcap-ros2-support (recordings)"}
"""Packages a command may need that an install can lack: a missing one is one line, exit 2
(a raw traceback ended `train`, `evolve`, `analyze --plot` in the onboard set)."""
EXIT_BROKEN_PIPE = 141
"""128 + SIGPIPE, what a tool killed by a closed pipe returns (the shell's convention)."""

Subcommand = tuple[
    str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]
]
"""(help, add_arguments, run)."""

SUBCOMMANDS: dict[str, Subcommand] = {
    "sim": (
        "fly the simulated blimp over ROS 2 (--core: the core closed loop alone)",
        loop.add_arguments, loop.run,
    ),
    "dataset": ("build a PD or I training dataset", training.add_dataset, training.run_dataset),
    "train": ("evolve one SNN with CMA-ES", training.add_train, training.run_train),
    "sweep": ("many training sessions on Ray", training.add_sweep, training.run_sweep),
    "design": (
        "write a designed start for closed-loop evolution (PD-LIF or integral net)",
        training.add_design, training.run_design,
    ),
    "evolve": (
        "closed-loop CMA-ES of the nets on randomised blimps, from imitation nets",
        training.add_evolve, training.run_evolve,
    ),
    "validate": (
        "fly controllers on the blimp and its variations",
        evaluation.add_validate, evaluation.run_validate,
    ),
    "inspect": (
        "open-loop behaviour checks of a net: held errors, ramp, pulse memory, spikes",
        core.add_inspect, core.run_inspect,
    ),
    "analyze": (
        "step-response figures and plots of recorded MCAP runs (--evaluate: re-run a controller)",
        analyze.add_arguments, analyze.run,
    ),
    "check": (
        "pass or fail a recorded run against the scenario's thresholds (--live: conduct it)",
        check.add_arguments, check.run,
    ),
    "replay": (
        "republish a recorded MCAP run over ROS 2 with its timing and /clock",
        replay.add_arguments, replay.run,
    ),
}  # fmt: skip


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
    startup.disarm()  # imported: the commands handle their signals from here on
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        trailing = getattr(args, "trailing", None)
        if extra and trailing and not any(e.startswith("-") for e in extra):
            # `dataset from-mcap --out D a.mcap`: argparse gives a "*" positional after
            # another positional nothing once an option came between; the files are runs
            getattr(args, trailing).extend(Path(e) for e in extra)
        elif extra:
            parser.parse_args(argv)  # (its error, exactly as without this)
    except SystemExit as exc:  # argparse printed its message; keep main() returning codes
        return int(exc.code) if isinstance(exc.code, int) else EXIT_USAGE
    try:
        return int(args.run(args))
    except ModuleNotFoundError as exc:
        root = (exc.name or "").split(".")[0]
        if root not in OPTIONAL:  # (a bug, not a missing install: keep its traceback)
            raise
        print(f"blimp-snn {args.command}: error: needs the Python package {OPTIONAL[root]}, "
              "which is not installed here (the onboard set leaves out the training and "
              "plotting packages); pip install -c requirements/constraints.txt -r "
              "requirements/workstation.txt", file=sys.stderr)  # fmt: skip
        return EXIT_USAGE
    except BrokenPipeError:  # `blimp-snn analyze run.mcap | head`: the reader left early
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # (so the exit's flush does not fail again)
        return EXIT_BROKEN_PIPE
    except BlimpSnnError as exc:
        print(f"blimp-snn {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:  # Ctrl-C before a command's own handling (torch, rclpy loading)
        print(f"blimp-snn {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
