"""``blimp-snn check RUN.mcap``: pass or fail a recorded run against the scenario's thresholds.

The compose test's ``check`` service and the native ``tests/test_scenario.py`` both end with
this command, reading one scenario file (``params/scenario.yaml``, see
:mod:`blimp_snn_ros.scenario`): the run must show the scenario's controller mode and setpoints,
cover its whole schedule, and every segment must keep within every threshold. The figures
are ``blimp-snn analyze``'s (:func:`blimp_snn_ros.analyze.analyze_flight`) on the recording
cut at the schedule's end, so a run that flew on past it scores the same.

Exit 0 when everything holds, 1 with the list of failed thresholds, 2 when the input is bad
(no such file, malformed scenario) or, with ``--live``, when the run never happened (a node
missing, simulated time stuck).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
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


def cut_flight(flight: Any, duration_s: float, h0: float | None = None) -> Any:
    """The flight up to ``duration_s`` (the schedule's end; the rest is a longer last hold).

    ``h0``: the start the first segment is measured from. The check passes the scenario's
    first setpoint, so the first segment is judged as the hold it is by design: if the
    blimp sagged while the nodes' last topics matched, that is start-up, not tracking, and
    the segment's steady-state figures still catch a blimp that never got there.
    """
    n = min(flight.t.size, max(2, round(duration_s / flight.dt)))
    return dataclasses.replace(
        flight, t=flight.t[:n], reference=flight.reference[:n], altitude=flight.altitude[:n],
        command=flight.command[:n], terms={k: v[:n] for k, v in flight.terms.items()},
        boundaries=flight.boundaries[flight.boundaries < n],
        h0=flight.h0 if h0 is None else h0,
    )  # fmt: skip


def _fmt(value: float, unit: str) -> str:
    return f"{value:.3f} {unit}" if unit == "m" else f"{value:.1f} {unit}"


def _segment(s: Any) -> str:
    return f"segment {s.index} ({s.direction} {s.start_m:.2f}->{s.target_m:.2f} m)"


NEVER = {
    "rise_time_s": "never reached 90 % of the step",
    "settling_time_s": "never settled into the band (outside it at the segment's end)",
}


def evaluate(flight: Any, scenario: Any) -> tuple[Any, list[str], list[str]]:
    """Score ``flight`` against ``scenario``: (RunAnalysis, failures, per-threshold lines)."""
    from blimp_snn_ros.analyze import analyze_flight
    from blimp_snn_ros.scenario import THRESHOLDS, covered_s, covers

    failures: list[str] = []
    dur = scenario.duration_s
    if not covers(flight, dur):
        failures.append(f"coverage: the recording holds {covered_s(flight):.1f} s of the "
                        f"scenario's {dur:g} s" + (f" ({flight.damage})" if flight.damage else ""))
    if flight.controller != scenario.mode:
        failures.append(f"mode: the recording flew {flight.controller!r} (from "
                        f"{flight.controller_source}); the scenario asks for {scenario.mode!r}")
    run = analyze_flight(cut_flight(flight, dur, scenario.levels[0]), band_m=scenario.band_m)
    flown = [round(float(flight.reference[b]), 3) for b in run.flight.boundaries]
    if len(flown) != len(scenario.levels) or any(
        abs(a - b) > 1e-3 for a, b in zip(flown, scenario.levels, strict=False)
    ):
        failures.append(f"setpoints: the recording flew {flown} m; the scenario asks for "
                        f"{scenario.levels} m")  # fmt: skip
    lines = []
    for key, limit in scenario.thresholds.items():
        fig, unit = THRESHOLDS[key]
        worst: tuple[float, Any] | None = None
        for s in run.steps:
            value = getattr(s, fig)
            if s.direction == "hold" and fig in (*NEVER, "overshoot_m"):
                continue
            if math.isnan(value):
                failures.append(f"{key}: {_segment(s)} {NEVER.get(fig, 'has no value')}"
                                f" (limit {_fmt(limit, unit)})")  # fmt: skip
                worst = (math.inf, s)
                continue
            if value > limit:
                failures.append(f"{key}: {_segment(s)} {fig} = {_fmt(value, unit)} > "
                                f"{_fmt(limit, unit)}")  # fmt: skip
            if worst is None or value > worst[0]:
                worst = (value, s)
        if worst is None:
            lines.append(f"  {key:<22} {_fmt(limit, unit):>9}  (no segment has this figure)")
        else:
            verdict = "ok" if worst[0] <= limit else "FAILED"
            shown = "never" if math.isinf(worst[0]) else _fmt(worst[0], unit)
            lines.append(f"  {key:<22} {_fmt(limit, unit):>9}  worst {shown:>9} in "
                         f"{_segment(worst[1])}  {verdict}")  # fmt: skip
    return run, failures, lines


def run(args: argparse.Namespace) -> int:
    from blimp_snn_core.metrics import format_table
    from blimp_snn_ros.analyze import _describe, report
    from blimp_snn_ros.flights import load_flight
    from blimp_snn_ros.scenario import load_scenario, run_live

    scenario = load_scenario(args.scenario)
    print(f"scenario {scenario.path}: {scenario.mode}, setpoints "
          f"{', '.join(f'{x:g}' for x in scenario.levels)} m held {scenario.hold_s:g} s "
          f"({scenario.duration_s:g} s), {scenario.speed:g}x real time", flush=True)  # fmt: skip
    flight = run_live(scenario, args.recording) if args.live else load_flight(args.recording)
    result, failures, lines = evaluate(flight, scenario)
    print(_describe(flight))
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
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")
        print(f"json: {args.json}")
    if failures:
        print(f"check FAILED ({len(failures)}):")
        print("\n".join(f"  - {f}" for f in failures))
        return EXIT_FAILED
    print("check passed")
    return 0
