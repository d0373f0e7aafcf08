"""Arguments of ``blimp-snn sim``: the ROS 2 closed loop, or ``--core`` for the core loop.

Kept import-light (argparse only): ``blimp-snn --help`` builds every subcommand's parser.
The core loop's own options (``--buoyancy``, ``--steps``, ``--hold``, ``--seed`` ...) are
shared; ``--params``, ``--h0`` and ``--signal`` apply to ``--core`` only.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

MODES = ("pid", "pd", "snn_pd", "pd_snn_i", "snn_full")
DEFAULT_SPEED = 10.0
"""Simulated seconds per wall second by default: 350 s of flight in ~35 s (make sim < 2 min)."""


def add_arguments(
    p: argparse.ArgumentParser, add_core: Callable[[argparse.ArgumentParser], None]
) -> None:
    """The core loop's arguments (with ``--mode`` widened to every mode), then the ROS ones."""
    add_core(p)
    for action in p._actions:  # widen the core's --mode: the ROS loop flies every mode
        if action.dest == "mode":
            action.choices, action.default = MODES, "snn_full"
            action.help = "controller mode (default snn_full; PID while no SNN is shipped)"
    p.add_argument(
        "--core",
        action="store_true",
        help="run the core closed loop in-process, without ROS (pid or pd only)",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=DEFAULT_SPEED,
        help=f"simulated seconds per wall second (default {DEFAULT_SPEED:g})",
    )
    p.add_argument("--out", default="runs", help="folder for the MCAP, PNG and node logs")
    p.add_argument("--pd-file", default="", help="PD net file (default: shipped)")
    p.add_argument("--i-file", default="", help="integral net file (default: shipped)")
    p.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS_DOMAIN_ID for the run (default: a private one from the pid)",
    )
    p.add_argument("--no-record", action="store_true", help="do not start the recorder")


def run(args: argparse.Namespace, run_core: Callable[[argparse.Namespace], int]) -> int:
    """``--core``: the core loop (the default mode there is the PID); else the ROS loop."""
    if args.core:
        if args.mode == "snn_full":
            args.mode = "pid"
        if args.mode not in ("pid", "pd"):
            from blimp_snn_core.errors import ConfigError

            raise ConfigError("--mode", None, f"--core flies pid or pd, not {args.mode!r}")
        return run_core(args)
    from blimp_snn_ros.loop import run_loop

    return run_loop(
        mode=args.mode,
        pd_file=args.pd_file,
        i_file=args.i_file,
        levels=args.steps,
        hold_s=args.hold,
        speed=args.speed,
        buoyancy=args.buoyancy,
        seed=args.seed,
        out_dir=args.out,
        domain_id=args.domain_id,
        record=not args.no_record,
    )
