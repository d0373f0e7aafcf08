"""``blimp-snn check RUN.mcap``: pass or fail a recorded run against the scenario's thresholds.

The compose test's ``check`` service and the native ``tests/test_scenario.py`` both end with
this command, reading one scenario file (``params/scenario.yaml``, see
:mod:`blimp_snn_core.records.scenario`, which also judges the run: mode, setpoints, coverage
and every threshold on ``analyze``'s figures of the run cut at the schedule's end).

``--live`` conducts the run first (:class:`~blimp_snn_ros.graph.conductor.Conductor`): the
nodes were started elsewhere (other containers, or the native test's processes); wait until
every node is up and its loop topics are matched, unpause the simulator, wait until
simulated time passes the schedule's end, then wait for the recorder's file to cover the
run. When the check exits, compose stops the rest and the recorder finalises the file.

Exit 0 when everything holds, 1 with the list of failed thresholds, 2 when the input is bad
(no such file, malformed scenario) or, with ``--live``, when the run never happened (a node
missing, simulated time stuck), 130 when interrupted.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

EXIT_FAILED = 1


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", type=Path, metavar="RUN.mcap", help="the recorded run")
    p.add_argument(
        "--scenario", type=Path, default=None,
        help="scenario file with the thresholds (default: the shipped params/scenario.yaml)",
    )  # fmt: skip
    p.add_argument(
        "--live", action="store_true",
        help="the run is starting now (rclpy): wait for its nodes, unpause the simulator, "
        "wait for the schedule's end and for RUN.mcap to cover it, then check",
    )  # fmt: skip
    p.add_argument("--json", type=Path, default=None, help="write figures and verdict here")


def run_live(scenario: Any, mcap: Path, *, log: Any = print) -> Any:
    """Wait for the nodes, unpause the sim, wait for the end and the recording; the Flight.

    Raises :class:`ScenarioError` when a node does not come up, leaves, or simulated time
    stops; returns the last readable Flight (it may fall short of the run if the recording
    never caught up: the check then fails on coverage).
    """
    from blimp_snn_core.records.scenario import (
        SETTLE_S,
        SIM_TAIL_S,
        ScenarioError,
        wait_for_recording,
    )
    from blimp_snn_ros.graph.conductor import Conductor

    names = set(scenario.nodes)
    end = scenario.duration_s + SIM_TAIL_S
    with Conductor("check", error=lambda src, problem: ScenarioError(src, None, problem)) as g:
        g.wait_ready(names, timeout_s=scenario.start_timeout_s, settle_s=SETTLE_S)
        log(f"all {len(names)} nodes up and matched: {', '.join(sorted(names))}; unpausing sim")
        g.unpause()
        g.fly(end, timeout_s=3 * end / scenario.speed + scenario.finish_timeout_s, watch=names)
        log(f"schedule ended at simulated t = {g.sim_time_s:.1f} s; waiting for {mcap}")
    return wait_for_recording(mcap, scenario.duration_s, scenario.finish_timeout_s)


def run(args: argparse.Namespace) -> int:
    from blimp_snn_core.metrics import format_table
    from blimp_snn_core.records.analyze import describe, report, write_json
    from blimp_snn_core.records.flights import load_flight
    from blimp_snn_core.records.scenario import evaluate, load_scenario
    from blimp_snn_ros.graph.conductor import Interrupted

    scenario = load_scenario(args.scenario)
    print(f"scenario {scenario.path}: {scenario.mode}, setpoints "
          f"{', '.join(f'{x:g}' for x in scenario.levels)} m held {scenario.hold_s:g} s "
          f"({scenario.duration_s:g} s), {scenario.speed:g}x real time", flush=True)  # fmt: skip
    try:
        flight = run_live(scenario, args.recording) if args.live else load_flight(args.recording)
    except Interrupted:
        print("check interrupted (SIGINT/SIGTERM) before the run ended")
        return 130
    result, failures, lines = evaluate(flight, scenario)
    print(describe(flight))
    print(f"figures over the first {scenario.duration_s:g} s, settling band "
          f"+-{100 * scenario.band_m:g} cm:")  # fmt: skip
    print(format_table(result.steps, result.summary))
    print(f"thresholds ({scenario.path}), each on every segment:")
    print("\n".join(lines))
    if args.json is not None:
        out = report([result], {flight.controller: [result]})
        out["check"] = {"scenario": str(scenario.path), "passed": not failures,
                        "failures": failures, "thresholds": scenario.thresholds,
                        "band_m": scenario.band_m}  # fmt: skip
        write_json(args.json, out)  # (an unusable path: one line naming it, exit 2)
        print(f"json: {args.json}")
    if failures:
        print(f"check FAILED ({len(failures)}):")
        print("\n".join(f"  - {f}" for f in failures))
        return EXIT_FAILED
    print("check passed")
    return 0
