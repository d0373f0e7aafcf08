"""``blimp-snn sim``: the whole closed loop over ROS 2, one process per node.

Process model: every node runs as its own console script (``sim``, ``setpoint``,
``controller``, ``motor`` with the ``sim`` backend, ``recorder``), exactly as on the blimp,
talking over real DDS. Why processes rather than one executor: rclpy runs callbacks under
one GIL, so one process would put the simulator's 100 Hz physics and the controller's tick
on the same core and in each other's way; separate processes use both cores of the build
machine (and the Pi's four), keep each node's timing its own, exercise the deployed
console scripts and DDS transport, and run the recorder (someone else's node) untouched.
The cost is start-up (the ROS wheels' bootstrap re-exec: ~1-2 s per process, in parallel).

Isolation: the children and this process join a private ``ROS_DOMAIN_ID`` (chosen from the
process id unless ``--domain-id``) with discovery limited to localhost, so a simulated
``motor_command`` can never reach a real blimp on the network.

Sequence: start the simulator paused (its clock reads 0), start the other nodes with
``use_sim_time``, wait until every node's publishers and subscriptions are matched, unpause
the simulator through its ``paused`` parameter, and wait until simulated time passes the
schedule's end (:class:`~blimp_snn_ros.graph.conductor.Conductor` does all of this, as for
``check --live``). Then SIGINT every child (the recorder finalises its MCAP), read the MCAP
back and score it with ``analyze``'s and ``check``'s code
(:func:`blimp_snn_core.records.analyze.analyze_flight` on the run cut at the schedule's
end), print the table and write ``analyze``'s plot. Ctrl-C (SIGINT reaches the children
too) or SIGTERM ends early the same way: the MCAP is finalised and the figures cover what
was flown; the exit code is then 130.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from blimp_snn_core.controllers import MODES, build_controller
from blimp_snn_core.errors import ConfigError, NoShippedNetError
from blimp_snn_core.records.contract import RECORDED
from blimp_snn_core.resources import param_file
from blimp_snn_ros.domain import domain_id_problem
from blimp_snn_ros.graph.conductor import Conductor, Interrupted, child_env

if TYPE_CHECKING:
    from blimp_snn_core.plants.params import ActuatorParams

DT_S = 0.1
NODES = ("sim", "setpoint", "controller", "motor", "recorder")
START_TIMEOUT_S = 60.0
SETTLE_S = 1.0
"""Wall seconds spun after every loop endpoint is on the graph, before the unpause. Why:
the monitor seeing both ends of a topic does not mean the two nodes have matched each
other yet, and a reliable message sent before they have is lost. Without it a lockstep
run's first tick once waited out its 1 s timeout for a motor answer ("no 1
actuator_states (0 came) ... at t = 0.10 s"; 1 of 3 full suite runs on a slow 2-core AMD
machine, 2026-12-17)."""
TAIL_S = 1.0
"""Simulated seconds flown past the schedule's end, so its last ticks are recorded."""
DEFAULT_SPEED = 10.0
"""Simulated seconds per wall second by default: 350 s of flight in ~35 s (make sim < 2 min)."""


def build(mode: str, pd_file: str, i_file: str) -> None:
    """Build the mode's controller once (to refuse a bad mode or file before any node starts).

    Raises :class:`NoShippedNetError` (from ``build_controller``) when a default (shipped)
    net file is missing.
    """
    build_controller(mode, pd_file=pd_file or None, i_file=i_file or None)


def resolve_mode(mode: str, pd_file: str, i_file: str) -> tuple[str, str]:
    """The mode to fly, and a notice when an SNN mode falls back to PID (no shipped nets)."""
    if mode not in MODES:
        raise ConfigError("--mode", None, f"{mode!r} is not one of {', '.join(MODES)}")
    try:
        build(mode, pd_file, i_file)
    except NoShippedNetError as exc:
        return "pid", (
            f"NOTICE: mode {mode} needs a trained controller, and none is shipped yet ({exc}). "
            "Flying the reference PID instead; pass --pd-file / --i-file to fly an SNN."
        )
    return mode, ""


def exe(name: str) -> str:
    """A console script of this installation (beside the running interpreter)."""
    path = Path(sys.executable).parent / name
    if not path.exists():
        raise ConfigError(name, None, f"console script not found at {path}; run `make sim`")
    return str(path)


def node_commands(
    *, mode: str, pd_file: str, i_file: str, levels: list[float], hold_s: float, speed: float,
    buoyancy: str | None, seed: int, h0: float, mcap: Path | None, lockstep: bool = False,
    params_file: str = "", actuator: ActuatorParams | None = None,
) -> dict[str, list[str]]:  # fmt: skip
    """The command line of each node: its params file, then this run's overrides.

    ``actuator``: the blimp file's servo turn, deadzone and saturation, for the motor node,
    which sequences the commands before the sim's rotors see them. Why: the sim node read
    ``--params``, the motor node only its own file, so a 3 s servo in the user's blimp
    flew a 0.5 s one (28.5 cm down-step overshoot over ROS, 50 cm with ``--core``)."""
    act = [] if actuator is None else [
        f"servo_reversal_time_s:={float(actuator.servo_reversal_time_s)!r}",
        f"deadzone_v:={float(actuator.deadzone_v)!r}", f"u_max_v:={float(actuator.u_max_v)!r}"]

    def cmd(name: str, *params: str, sim_time: bool = True) -> list[str]:
        out = [exe(name), "--ros-args"]
        if (param_file(".") / f"{name}.yaml").exists():
            out += ["--params-file", str(param_file(f"{name}.yaml"))]
        if sim_time:
            out += ["-p", "use_sim_time:=true"]
        for p in params:
            out += ["-p", p]
        return out

    cmds = {
        "sim": cmd(
            "sim", f"real_time_factor:={speed}", "paused:=true",
            *([f"buoyancy:={buoyancy}"] if buoyancy else []),
            f"seed:={seed}", f"initial_altitude_m:={h0}",
            *(["lockstep:=true"] if lockstep else []),
            *([f"params_file:={_quoted(params_file)}"] if params_file else []), sim_time=False,
        ),
        "setpoint": cmd(
            "setpoint", "schedule:=steps",
            "levels:=[" + ",".join(f"{x:.6f}" for x in levels) + "]", f"hold_s:={hold_s}",
        ),
        "controller": cmd(
            "controller", f"mode:={mode}",
            *([f"pd_file:={_quoted(pd_file)}"] if pd_file else []),
            *([f"i_file:={_quoted(i_file)}"] if i_file else []),
        ),
        "motor": cmd("motor", "backend:=sim", *act),
    }  # fmt: skip
    if mcap is not None:
        # (the recorder fills strftime fields in its path: a literal % is written %%; a
        # folder like runs/50%off made it record to another name, never renamed, and the
        # scoring found no file)
        cmds["recorder"] = cmd(
            "recorder", f"path:={_quoted(str(mcap).replace('%', '%%'))}",
            "topics:=[" + ",".join(RECORDED) + "]",
        )
    return cmds


DEFAULT_LEVELS = (0.5, 1.0, 1.5, 1.0, 0.5)
"""The setpoints flown when ``--steps`` is not given, m (each held ``--hold`` s)."""


def _quoted(path: str | Path) -> str:
    """A path as a YAML double-quoted string for ``-p name:=value``: rcl parses the value as
    YAML, so a plain ``a #b`` or ``a: b`` in a path was cut or broke the value."""
    return json.dumps(str(path))


def check_loop_args(*, levels: list[float], hold_s: float, speed: float, lockstep: bool,
                    seed: int, domain_id: int | None) -> None:  # fmt: skip
    """Refuse what a node would refuse only after the graph started, naming the flag."""
    from blimp_snn_core.gate import MAX_RANGE_M, MIN_RANGE_M
    from blimp_snn_core.schedule import MAX_HOLD_S

    if not (math.isfinite(hold_s) and DT_S <= hold_s <= MAX_HOLD_S):
        raise ConfigError("--hold", None, f"{hold_s:g}: need {DT_S:g} <= hold <= "
                          f"{MAX_HOLD_S:g} s")  # fmt: skip
    if not (0.01 <= speed <= 100 or (lockstep and speed == 0)):
        raise ConfigError("--speed", None, f"{speed:g}: need 0.01 <= speed <= 100 "
                          "(0 = as fast as possible, with --lockstep)")  # fmt: skip
    bad = [x for x in levels if not (math.isfinite(x) and MIN_RANGE_M <= x <= MAX_RANGE_M)]
    if not levels or bad:
        raise ConfigError("--steps", None, f"{bad[0] if bad else 'none'}: setpoints are "
                          f"heights in [{MIN_RANGE_M:g}, {MAX_RANGE_M:g}] m")  # fmt: skip
    if not 0 <= seed < 2**31:
        raise ConfigError("--seed", None, f"{seed}: need 0 <= seed < 2^31")
    problem = domain_id_problem(str(domain_id)) if domain_id is not None else None
    if problem:
        raise ConfigError("--domain-id", None, problem)


def run_loop(
    *,
    mode: str = "snn_full",
    pd_file: str = "",
    i_file: str = "",
    levels: list[float] | None = None,
    hold_s: float = 70.0,
    speed: float = 5.0,
    buoyancy: str | None = None,
    seed: int = 0,
    out_dir: str | Path = "runs",
    domain_id: int | None = None,
    record: bool = True,
    plot: bool = True,
    lockstep: bool = False,
    h0: float | None = None,
    params_file: str = "",
) -> int:
    """Fly the schedule over ROS 2; score the recording; return the exit code.

    ``lockstep``: the simulator holds each control tick until its command is in (see the
    sim node); ``speed`` 0 then runs as fast as the loop answers.
    """
    import time

    levels = list(levels) if levels else list(DEFAULT_LEVELS)
    check_loop_args(levels=levels, hold_s=hold_s, speed=speed, lockstep=lockstep, seed=seed,
                    domain_id=domain_id)  # fmt: skip
    if params_file and not Path(params_file).is_file():
        raise ConfigError("--params", None, f"{params_file}: no such file")
    # the start (--h0, else the first level) in the room, with the blimp file as the sim
    # node will read it (a bad file is refused here too)
    from blimp_snn_core.plants.params import (
        START_FROM_STEPS,
        check_levels_in_room,
        check_start_altitude,
        load_blimp_params,
    )

    room = load_blimp_params(params_file or None, buoyancy=buoyancy)
    check_start_altitude(levels[0] if h0 is None else h0, room,
                         START_FROM_STEPS if h0 is None else "--h0")  # fmt: skip
    check_levels_in_room(levels, room)
    h0 = levels[0] if h0 is None else h0
    asked = mode
    mode, notice = resolve_mode(mode, pd_file, i_file)
    if notice:
        print(notice, flush=True)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", None, f"{out}: cannot use it as the run's folder "
                          f"({exc.strerror or exc})") from None  # fmt: skip
    if record and importlib.util.find_spec("blimp_snn_ros.nodes.recorder") is None:
        print("warning: the recorder node is not installed; no MCAP this run", flush=True)
        record = False
    final = (out / f"sim_{mode}.mcap").resolve() if record else None
    # Record beside the last run's file (hidden: no runs/*.mcap glob takes it) and replace
    # it once this run flies: a run refused at start (a bad net file, a node that exits)
    # leaves the last recording as it was.
    mcap = final.with_name(f".sim_{mode}.recording.mcap") if final is not None else None
    if mcap is not None and mcap.exists():
        mcap.unlink()  # (left by a run killed before it could rename it)
    domain = domain_id if domain_id is not None else 150 + os.getpid() % 80
    duration = hold_s * len(levels)
    cmds = node_commands(
        mode=mode, pd_file=pd_file, i_file=i_file, levels=levels, hold_s=hold_s, speed=speed,
        buoyancy=buoyancy, seed=seed, h0=h0, mcap=mcap, lockstep=lockstep,
        params_file=str(Path(params_file).resolve()) if params_file else "",
        actuator=room.actuator,
    )  # fmt: skip
    pace = "as fast as possible" if speed == 0 else f"{speed:g}x real time"
    print(
        f"{mode} on the {room.buoyancy} blimp over ROS 2 (domain {domain}), setpoints "
        f"{', '.join(f'{x:g}' for x in levels)} m held {hold_s:g} s, {pace}"
        + (", lockstep" if lockstep else "")
        + (f" (asked for {asked})" if asked != mode else ""),
        flush=True,
    )
    interrupted = False
    report = [duration / 5]

    def progress(t: float) -> None:
        while t >= report[0] and report[0] <= duration:
            print(f"  t = {report[0]:5.0f} s of {duration:g} s", flush=True)
            report[0] += duration / 5

    wall0 = time.monotonic()
    flying = False
    try:
        with Conductor("sim_monitor", domain_id=domain) as graph:
            try:
                graph.start(cmds, child_env(domain), out)
                graph.wait_ready(cmds, timeout_s=START_TIMEOUT_S, settle_s=SETTLE_S)
                graph.unpause()
                flying = True
                print(f"all nodes up after {time.monotonic() - wall0:.1f} s; flying", flush=True)
                t_fly = time.monotonic()
                allowed = 3 * duration / (speed or 10.0) + 60  # unpaced: at least 10x
                graph.fly(duration + TAIL_S, timeout_s=allowed, progress=progress)
                wall_fly = time.monotonic() - t_fly
            except Interrupted:
                interrupted = True
                wall_fly = time.monotonic() - wall0
                print(f"\ninterrupted at t = {graph.sim_time_s:.1f} s; stopping the nodes",
                      flush=True)  # fmt: skip
            t_sim = graph.sim_time_s
            graph.stop()
            codes = {name: p.returncode for name, p in graph.children.items()}
    finally:
        if mcap is not None and mcap.exists():
            if flying:
                os.replace(mcap, final)
            else:
                mcap.unlink()
    if not flying:  # (interrupted during the start: nothing flew)
        print("stopped before the flight; no recording (the last one is kept)")
        return 130
    mcap = final
    for name, code in codes.items():
        if code not in (0, -signal.SIGINT):  # SIGINT before the node installed its handler
            print(f"warning: {name} exited with {code}; see {out / name}.log")
    print(f"flew {min(t_sim, duration):.1f} s simulated in {wall_fly:.1f} s wall "
          f"({t_sim / max(wall_fly, 1e-9):.1f}x)")  # fmt: skip
    if mcap is None:
        print("no recording (--no-record): no figures")
        return 130 if interrupted else 0
    code = score(mcap, duration=min(t_sim, duration), h0=h0, png=out / f"sim_{mode}.png"
                 if plot else None)  # fmt: skip
    return 130 if interrupted else code


def score(mcap: Path, *, duration: float, h0: float, png: Path | None) -> int:
    """Read the run back and print ``analyze``'s figures (the run cut at ``duration``)."""
    from blimp_snn_core.errors import RecordError
    from blimp_snn_core.metrics import format_table
    from blimp_snn_core.records.analyze import analyze_flight, cut_flight, plot_runs
    from blimp_snn_core.records.flights import load_flight

    try:
        flight = load_flight(mcap)
    except RecordError as exc:
        print(f"warning: no figures: {exc}")
        return 1
    if flight.t.size < 2 or duration < 2 * DT_S:
        print("too little flown to score")
        return 1
    run = analyze_flight(cut_flight(flight, duration, h0))
    print(f"figures from the recording ({flight.altitude_source}, "
          f"{flight.messages} messages{'; ' + flight.damage if flight.damage else ''})")
    for note in flight.notes:  # (missed ticks, late ticks, dropped readings: as analyze)
        print(f"  note: {note}")
    print(format_table(run.steps, run.summary))
    print(f"MCAP: {mcap}")
    if png is not None:
        print(f"plot: {plot_runs(png.resolve(), {flight.controller: [run]})}")
    return 0


# ---------------------------------------------------------------------------------------------
# The ``blimp-snn sim`` subcommand (the core loop's arguments, with ROS's added)
# ---------------------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The core loop's arguments (with ``--mode`` widened to every mode), then the ROS ones.

    ``--params`` and ``--h0`` go to the sim node; ``--signal measured`` is ``--core``'s
    only (the ROS loop scores the recorded true altitude, ``sim/altitude``).
    """
    from blimp_snn_core.commands import add_sim

    add_sim(p)
    for action in p._actions:  # widen the core's --mode: the ROS loop flies every mode
        if action.dest == "mode":
            action.choices, action.default = MODES, None  # (None: snn_full, --core pid)
            action.help = "controller mode (default snn_full; with --core, pid)"
    p.add_argument(
        "--core", action="store_true",
        help="run the core closed loop in-process, without ROS (pid or pd only)",
    )  # fmt: skip
    p.add_argument(
        "--speed", type=float, default=None,
        help=f"simulated seconds per wall second (default {DEFAULT_SPEED:g}); with "
        "--lockstep, 0 = as fast as the loop answers",
    )  # fmt: skip
    p.add_argument(
        "--lockstep", action="store_true",
        help="hold each control tick until the controller's command (and the motor's state) "
        "is in, so the figures do not depend on --speed",
    )  # fmt: skip
    p.add_argument("--out", default=None,
                   help="folder for the MCAP, PNG and node logs (default runs)")  # fmt: skip
    p.add_argument("--pd-file", default="", help="PD net file (default: shipped)")
    p.add_argument("--i-file", default="", help="integral net file (default: shipped)")
    p.add_argument(
        "--domain-id", type=int, default=None,
        help="ROS_DOMAIN_ID for the run (default: a private one from the pid)",
    )  # fmt: skip
    p.add_argument("--no-record", action="store_true", help="do not start the recorder")


ROS_ONLY = {"--speed": "speed", "--lockstep": "lockstep", "--out": "out",
            "--pd-file": "pd_file", "--i-file": "i_file", "--domain-id": "domain_id",
            "--no-record": "no_record"}  # fmt: skip
"""The ROS loop's flags, each refused with ``--core`` (which has no nodes, files or speed)."""


def run(args: argparse.Namespace) -> int:
    """``--core``: the core loop (the default mode there is the PID); else the ROS loop.

    With ``--core`` an explicit SNN mode and every ROS-only flag are refused: the core loop
    used to fly the PID for ``--core --mode snn_full --pd-file NET.json`` without a word,
    its default mode and an explicit one being the same value, and to drop ``--out`` or
    ``--lockstep`` unread."""
    if args.core:
        from blimp_snn_core.commands import run_sim

        args.mode = args.mode or "pid"
        if args.mode not in ("pid", "pd"):
            raise ConfigError("--mode", None, f"--core flies pid or pd, not {args.mode!r}")
        given = [flag for flag, dest in ROS_ONLY.items()
                 if getattr(args, dest, None) not in (None, False, "")]  # fmt: skip
        if given:
            raise ConfigError(given[0], None, f"for the ROS loop only; --core (in-process: no "
                              f"nodes, no recording) does not take {', '.join(given)}")  # fmt: skip
        return run_sim(args)
    args.mode = args.mode or "snn_full"
    args.speed = DEFAULT_SPEED if args.speed is None else args.speed
    args.out = "runs" if args.out is None else args.out
    if args.signal != "altitude":
        raise ConfigError("--signal", None, f"{args.signal!r} is for --core; the ROS loop "
                          "scores the recorded true altitude (sim/altitude)")  # fmt: skip
    return run_loop(
        mode=args.mode, pd_file=args.pd_file, i_file=args.i_file, levels=args.steps,
        hold_s=args.hold, speed=args.speed, buoyancy=args.buoyancy, seed=args.seed,
        out_dir=args.out, domain_id=args.domain_id, record=not args.no_record,
        lockstep=args.lockstep, h0=args.h0, params_file=args.params or "",
    )  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """``python -m blimp_snn_ros.graph.loop``: ``blimp-snn sim`` without the CLI table."""
    parser = argparse.ArgumentParser(prog="blimp-snn sim")
    add_arguments(parser)
    return run(parser.parse_args(argv if argv is not None else sys.argv[1:]))


if __name__ == "__main__":
    sys.exit(main())
