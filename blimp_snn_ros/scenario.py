"""The compose test's scenario (``params/scenario.yaml``) and the live side of ``blimp-snn check``.

One file defines the run and its pass/fail thresholds, for the containers and for the native
test alike: it is a ROS 2 parameter file that every node gets after its own
``params/<node>.yaml``, plus a ``check`` section that only :mod:`blimp_snn_ros.check` reads.
What is read from it: the nodes (every section but ``check``), the setpoint schedule
(``setpoint.levels``, ``setpoint.hold_s``: the run lasts ``len(levels) * hold_s``), the speed
(``sim.real_time_factor``, for the wall-clock timeouts), the mode the recording must show
(``controller.mode``), and ``check``'s settling band, thresholds and timeouts.

:func:`run_live` drives a run whose nodes were started elsewhere (other containers, or the
native test's processes): it waits until every node is up and its topics are matched,
unpauses the simulator, waits until simulated time passes the schedule's end, then waits for
the recorder's file to cover the run. Why the check waits on the file rather than on the
recorder exiting: in compose, ``--abort-on-container-exit`` ends the whole run when ANY
container exits, so the recorder must keep running until the check is done; it closes a
chunk every ``flush_period_s`` (0.5 s), and the reader takes a file without its footer up to
its last complete chunk, so the run is readable a second after its end. When the check
exits, compose stops the rest and the recorder finalises the file (SIGTERM).

This is a small launcher of its own rather than :mod:`blimp_snn_ros.loop`'s, because that one
starts the node processes itself; here they are started by compose (or by the test from the
compose file), and this side only conducts.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from blimp_snn_core.errors import ConfigError

CHECK = "check"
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
STALL_S = 20.0
"""Wall seconds without /clock advancing before the live check gives up."""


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
    if not ok or not math.isfinite(value) or value <= low:
        raise ScenarioError(src, field, f"must be a number > {low:g}, got {value!r}")
    return float(value)


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read and validate a scenario file (default: the shipped ``params/scenario.yaml``)."""
    import yaml

    from blimp_snn_core.controllers import MODES
    from blimp_snn_core.resources import param_file

    path = Path(path) if path is not None else param_file("scenario.yaml")
    src = str(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        problem = f"cannot read the scenario ({exc.strerror or exc})"
        raise ScenarioError(src, None, problem) from None
    except yaml.YAMLError as exc:
        raise ScenarioError(src, None, f"not valid YAML ({exc})") from None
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
    hold = _number(src, "setpoint.hold_s", sp.get("hold_s"), low=0.1)
    speed = _number(src, "sim.real_time_factor", sections["sim"].get("real_time_factor"))
    mode = sections["controller"].get("mode")
    if mode not in MODES:
        raise ScenarioError(src, "controller.mode", f"{mode!r} is not one of {', '.join(MODES)}")
    limits = check.get("thresholds")
    if not isinstance(limits, dict) or not limits:
        raise ScenarioError(src, "check.thresholds", "expected a mapping of limits")
    unknown = sorted(set(limits) - set(THRESHOLDS))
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


# ---------------------------------------------------------------------------------------------
# Live: conduct a run whose nodes run elsewhere
# ---------------------------------------------------------------------------------------------

NEED_PUBLISHERS = {"range": 1, "altitude_setpoint": 1, "motor_command": 1, "actuator_state": 1}
NEED_SUBSCRIBERS = {"range": 2, "altitude_setpoint": 2, "motor_command": 2, "actuator_state": 2}
"""Endpoints of a matched loop: controller and recorder read range and the setpoint; motor and
recorder the command; sim and recorder the actuator state."""


def run_live(
    scenario: Scenario, mcap: Path, *, log: Callable[[str], None] = print
) -> Any:
    """Wait for the nodes, unpause the sim, wait for the end and the recording; the Flight.

    Raises :class:`ScenarioError` when a node does not come up, leaves, or simulated time
    stops; returns the last readable :class:`~blimp_snn_ros.flights.Flight` (it may fall
    short of the run if the recording never caught up: the check then fails on coverage).
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("check", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    sim_time = [0.0, time.monotonic()]  # latest /clock, s; wall time it last advanced

    def on_clock(msg: Clock) -> None:
        t = msg.clock.sec + msg.clock.nanosec * 1e-9
        if t > sim_time[0]:
            sim_time[0], sim_time[1] = t, time.monotonic()

    node.create_subscription(Clock, "/clock", on_clock, 10)
    names = set(scenario.nodes)
    try:
        _wait_graph(node, ex, names, scenario.start_timeout_s)
        log(f"all {len(names)} nodes up and matched: {', '.join(sorted(names))}; unpausing sim")
        fut = AsyncParameterClient(node, "sim").set_parameters([Parameter("paused", value=False)])
        ex.spin_until_future_complete(fut, timeout_sec=10.0)
        if not fut.done() or not all(r.successful for r in fut.result().results):
            raise ScenarioError("sim", "paused", "the simulator did not accept the unpause")
        end = scenario.duration_s + SIM_TAIL_S
        deadline = time.monotonic() + 3 * end / scenario.speed + scenario.finish_timeout_s
        next_look = time.monotonic() + 2.0
        while sim_time[0] < end:
            ex.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if now - sim_time[1] > STALL_S:
                raise ScenarioError("sim", None, f"simulated time stopped at "
                                    f"{sim_time[0]:.1f} s of {end:g} s")  # fmt: skip
            if now > deadline:
                raise ScenarioError("sim", None, f"simulated time reached only {sim_time[0]:.1f}"
                                    f" s of {end:g} s in the time allowed")  # fmt: skip
            if now > next_look:
                gone = names - set(node.get_node_names())
                if gone:
                    raise ScenarioError(sorted(gone)[0], None,
                                        "node left the graph during the run (crashed?)")
                next_look = now + 2.0
        log(f"schedule ended at simulated t = {sim_time[0]:.1f} s; waiting for {mcap}")
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return wait_for_recording(mcap, scenario.duration_s, scenario.finish_timeout_s)


def _wait_graph(node: Any, ex: Any, names: set[str], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        ex.spin_once(timeout_sec=0.1)
        seen = set(node.get_node_names())
        pubs = {t: node.count_publishers(t) for t in NEED_PUBLISHERS}
        subs = {t: node.count_subscribers(t) for t in NEED_SUBSCRIBERS}
        if (names <= seen and all(pubs[t] >= k for t, k in NEED_PUBLISHERS.items())
                and all(subs[t] >= k for t, k in NEED_SUBSCRIBERS.items())):  # fmt: skip
            break
        if time.monotonic() > deadline:
            missing = sorted(names - seen)
            raise ScenarioError(
                "start-up", None,
                f"not ready after {timeout_s:g} s: "
                + (f"nodes missing: {', '.join(missing)}" if missing else
                   f"topics not matched (publishers {pubs}, subscribers {subs})"),
            )  # fmt: skip
    end = time.monotonic() + SETTLE_S  # let the endpoints that were just discovered match
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)


def covered_s(flight: Any) -> float:
    """Simulated seconds of the run the flight holds (its last tick plus one period)."""
    return float(flight.t[-1]) + flight.dt


def covers(flight: Any, duration_s: float) -> bool:
    """Whether the flight holds the whole run: two ticks of slack, because the schedule
    starts at the setpoint node's first tick, up to a tick after its first message."""
    return covered_s(flight) >= duration_s - 2 * flight.dt - 1e-6


def wait_for_recording(mcap: Path, duration_s: float, timeout_s: float) -> Any:
    """Poll the (growing) MCAP until it covers ``duration_s``; the last readable Flight."""
    from blimp_snn_ros.flights import FlightError, load_flight

    deadline = time.monotonic() + timeout_s
    flight, error = None, None
    while True:
        try:
            flight = load_flight(mcap)
            if covers(flight, duration_s):
                return flight
        except FlightError as exc:  # not there yet, or no setpoint recorded yet
            error = exc
        if time.monotonic() > deadline:
            if flight is not None:
                return flight
            raise ScenarioError(str(mcap), None, f"no readable recording after {timeout_s:g} s"
                                f" ({error})")  # fmt: skip
        time.sleep(0.5)
