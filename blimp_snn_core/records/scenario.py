"""The compose test's scenario (``params/scenario.yaml``) and the pass/fail of a run against it.

One file defines the run and its pass/fail thresholds, for the containers and for the native
test alike: it is a ROS 2 parameter file that every node gets after its own
``params/<node>.yaml``, plus a ``check`` section that only ``blimp-snn check`` reads.
What is read from it: the nodes (every section but ``check``), the setpoint schedule
(``setpoint.levels``, ``setpoint.hold_s``: the run lasts ``len(levels) * hold_s``), the speed
(``sim.real_time_factor``, for the wall-clock timeouts), the mode the recording must show
(``controller.mode``), and ``check``'s settling band, thresholds and timeouts.

:func:`evaluate` judges a recorded :class:`~blimp_snn_core.records.flights.Flight`: the
scenario's mode and setpoints, the whole schedule covered, every segment within every
threshold, on ``analyze``'s figures of the run cut at the schedule's end. The live side
(``check --live``: wait for the nodes, unpause, wait for the end) is the ROS graph
conductor's (``blimp_snn_ros.graph``); it ends in :func:`wait_for_recording` here. Why the
check waits on the file rather than on the recorder exiting: in compose,
``--abort-on-container-exit`` ends the whole run when ANY container exits, so the recorder
must keep running until the check is done; it closes a chunk every ``flush_period_s``
(0.5 s), and the reader takes a file without its footer up to its last complete chunk, so
the run is readable a second after its end.
"""

from __future__ import annotations

import math
import reprlib
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from blimp_snn_core.errors import ConfigError, RecordError
from blimp_snn_core.inputs import read_yaml

CHECK = "check"
CHECK_KEYS = ("thresholds", "band_m", "start_timeout_s", "finish_timeout_s")
"""What the ``check`` section may hold; anything else is refused, naming it."""
THRESHOLDS: dict[str, tuple[str, str]] = {
    # threshold key: (StepMetrics field, unit)
    "max_rise_time_s": ("rise_time_s", "s"),
    "max_overshoot_m": ("overshoot_m", "m"),
    "max_settling_time_s": ("settling_time_s", "s"),
    "max_ss_error_m": ("ss_error_m", "m"),
    "max_oscillation_m": ("oscillation_m", "m"),
}
"""The thresholds a scenario may set; each limits its figure on every segment of the run."""
STEP_ONLY = ("rise_time_s", "overshoot_m", "settling_time_s")
"""Figures a hold segment (no setpoint change) does not have."""
REQUIRED_NODES = ("sim", "setpoint", "controller", "recorder")
SIM_TAIL_S = 1.0
"""Simulated seconds flown past the schedule's end, so its last ticks are recorded."""
SETTLE_S = 2.0
"""Wall seconds between "every endpoint discovered" and the unpause, for the matches."""


class ScenarioError(ConfigError):
    """The scenario file is missing, malformed or inconsistent (names file and field)."""


@dataclass(frozen=True)
class Scenario:
    """What a scenario file says; see the module doc for where each value comes from."""

    path: Path
    nodes: dict[str, dict[str, Any]]
    """Node name -> the ``ros__parameters`` the file gives it."""
    levels: list[float]
    hold_s: float
    speed: float
    mode: str
    band_m: float
    thresholds: dict[str, float]
    start_timeout_s: float
    finish_timeout_s: float

    @property
    def duration_s(self) -> float:
        """Length of the setpoint schedule, simulated s."""
        return self.hold_s * len(self.levels)


def _number(src: str, field: str, value: Any, *, low: float = 0.0) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    try:
        ok = ok and math.isfinite(value) and value > low
    except OverflowError:  # a YAML integer beyond the float range
        ok = False
    if not ok:
        raise ScenarioError(src, field, f"must be a number > {low:g}, got {reprlib.repr(value)}")
    return float(value)


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read and validate a scenario file (default: the shipped ``params/scenario.yaml``)."""

    from blimp_snn_core.records.contract import MODES
    from blimp_snn_core.resources import param_file

    path = Path(path) if path is not None else param_file("scenario.yaml")
    src = str(path)
    data = read_yaml(path, ScenarioError, "the scenario")
    if not isinstance(data, dict):
        raise ScenarioError(src, None, "expected sections 'node: {ros__parameters: {...}}'")
    sections: dict[str, dict[str, Any]] = {}
    for name, body in data.items():
        params = body.get("ros__parameters") if isinstance(body, dict) else None
        if not isinstance(params, dict):
            raise ScenarioError(src, str(name), "expected a 'ros__parameters' mapping")
        sections[str(name)] = params
    check = sections.pop(CHECK, None)
    if check is None:
        raise ScenarioError(src, CHECK, "missing: the check section holds the thresholds")
    missing = [n for n in REQUIRED_NODES if n not in sections]
    if missing:
        raise ScenarioError(src, None, f"missing node section(s) {', '.join(missing)}")
    sp = sections["setpoint"]
    if sp.get("schedule", "steps") != "steps":
        raise ScenarioError(src, "setpoint.schedule", "the check needs schedule 'steps'")
    levels = sp.get("levels")
    if not isinstance(levels, list) or not levels:
        raise ScenarioError(src, "setpoint.levels", f"expected a list of heights, got {levels!r}")
    levels = [_number(src, f"setpoint.levels[{i}]", v) for i, v in enumerate(levels)]
    for i in range(1, len(levels)):  # (accepted, it could never pass: the setpoint publishes
        if levels[i] == levels[i - 1]:  # changes only, so the run showed one level fewer)
            raise ScenarioError(src, f"setpoint.levels[{i}]",
                                f"{levels[i]:g} repeats the level before it; the recording "
                                "shows one step fewer, so the check cannot match: give each "
                                "level once (a longer hold is a larger hold_s)")  # fmt: skip
    hold = _number(src, "setpoint.hold_s", sp.get("hold_s"), low=0.1)
    speed = _number(src, "sim.real_time_factor", sections["sim"].get("real_time_factor"))
    mode = sections["controller"].get("mode")
    if mode not in MODES:
        raise ScenarioError(src, "controller.mode", f"{mode!r} is not one of {', '.join(MODES)}")
    stray = sorted(set(check) - set(CHECK_KEYS), key=str)  # (a typo fell back to a default:
    if stray:  # band_mm: 0.10 checked a 0.05 m band, and the run failed on settling time)
        raise ScenarioError(src, f"check.{stray[0]}",
                            f"unknown key; known: {', '.join(CHECK_KEYS)}")  # fmt: skip
    limits = check.get("thresholds")
    if not isinstance(limits, dict) or not limits:
        raise ScenarioError(src, "check.thresholds", "expected a mapping of limits")
    unknown = sorted(set(limits) - set(THRESHOLDS), key=str)  # keys may mix types
    if unknown:
        raise ScenarioError(src, f"check.thresholds.{unknown[0]}",
                            f"unknown threshold; known: {', '.join(THRESHOLDS)}")  # fmt: skip
    thresholds = {k: _number(src, f"check.thresholds.{k}", v) for k, v in limits.items()}
    return Scenario(
        path=path, nodes=sections, levels=levels, hold_s=hold, speed=speed, mode=mode,
        band_m=_number(src, "check.band_m", check.get("band_m", 0.05)),
        thresholds=thresholds,
        start_timeout_s=_number(src, "check.start_timeout_s", check.get("start_timeout_s", 90)),
        finish_timeout_s=_number(src, "check.finish_timeout_s",
                                 check.get("finish_timeout_s", 60)),
    )  # fmt: skip


def covered_s(flight: Any) -> float:
    """Simulated seconds of the run the flight holds (its last tick plus one period)."""
    return float(flight.t[-1]) + flight.dt


def covers(flight: Any, duration_s: float) -> bool:
    """Whether the flight holds the whole run: two ticks of slack, because the schedule
    starts at the setpoint node's first tick, up to a tick after its first message."""
    return covered_s(flight) >= duration_s - 2 * flight.dt - 1e-6


def wait_for_recording(mcap: Path, duration_s: float, timeout_s: float) -> Any:
    """Poll the (growing) MCAP until it covers ``duration_s``; the last readable Flight."""
    from blimp_snn_core.records.flights import load_flight

    deadline = time.monotonic() + timeout_s
    flight, error = None, None
    while True:
        try:
            flight = load_flight(mcap)
            if covers(flight, duration_s):
                return flight
        except RecordError as exc:  # not there yet, or no setpoint recorded yet
            error = exc
        if time.monotonic() > deadline:
            if flight is not None:
                return flight
            raise ScenarioError(str(mcap), None, f"no readable recording after {timeout_s:g} s"
                                f" ({error})")  # fmt: skip
        time.sleep(0.5)


# ---------------------------------------------------------------------------------------------
# Pass / fail
# ---------------------------------------------------------------------------------------------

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
    from blimp_snn_core.records.analyze import analyze_flight, cut_flight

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


