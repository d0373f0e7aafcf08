"""The ``setpoint`` node: altitude reference schedules on ``altitude_setpoint`` (latched).

``schedule`` picks the source, all built by :mod:`blimp_snn_core.schedule`:

* ``steps``: ``levels`` (m) each held ``hold_s`` (the paper's 0.5 / 1.0 / 1.5 m for 70 s);
* ``random``: seeded heights 0.4-1.8 m, steps 0.3-1.0 m, held 20-35 s, for ``duration_s``;
* ``file``: a YAML file (:func:`load_schedule_file`), e.g.::

      steps:
        - {altitude_m: 0.5, hold_s: 30}
        - {altitude_m: 1.2, hold_s: 45}

The schedule starts at the node's first timer tick on the node clock (with ``use_sim_time``
that is the first tick of simulated time, however late the node started) and is sampled
every ``dt`` (0.1 s); a value is published when it changes (SETPOINT_QOS is transient
local, so late joiners get the current one). The first height is also published at start.
After the end the last height holds, or the schedule restarts when ``repeat`` is true.
When simulated time goes back (a restarted simulation, a looped bag) the schedule
restarts from the first height at the next tick. On wall time the schedule runs on the
steady clock, so a step of the system clock neither restarts nor skips it.
Changing any schedule parameter at run time rebuilds the schedule (a bad value or file is
refused with the reason, as is any unforeseen failure: the old schedule keeps running) and
restarts it from the next tick.

Limits, so that the node never publishes a height the controller refuses, nor builds a
schedule that cannot fit in memory: heights finite and inside the controller's valid
range (:data:`blimp_snn_core.gate.MIN_RANGE_M` - :data:`~blimp_snn_core.gate.MAX_RANGE_M`,
the controller's ``min_range_m`` / ``max_range_m`` defaults), each hold finite and at most
:data:`MAX_HOLD_S` (the ``hold_s`` parameter's upper bound), the whole schedule at most
:data:`MAX_HOLD_S` too (the ``duration_s`` bound; the schedule is sampled every ``dt``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from blimp_snn_core.errors import BlimpSnnError, ConfigError
from blimp_snn_core.gate import MAX_RANGE_M, MIN_RANGE_M
from blimp_snn_core.inputs import read_yaml
from blimp_snn_core.schedule import (
    PAPER_HOLD_S,
    Schedule,
    random_schedule,
    step_schedule,
)
from blimp_snn_ros.common import (
    OK,
    SETPOINT_QOS,
    SETPOINT_TOPIC,
    Diagnostics,
    accept,
    add_parameter_callbacks,
    declare,
    elapsed_s,
    named_file,
    refuse,
    refuse_unexpected,
    run,
)
from blimp_snn_ros.timers import Ticker

KINDS = ("steps", "random", "file")
SCHEDULE_PARAMS = ("schedule", "levels", "hold_s", "duration_s", "seed", "file")
DT_S = 0.1
PARAMS_SOURCE = "setpoint parameters"
MAX_HOLD_S = 1e6
"""Upper bound of ``hold_s`` and ``duration_s`` and of each hold and the length of a schedule:
the schedule is sampled every DT_S (8 bytes a sample), so 1e6 s is 80 MB."""


def check_length(holds: list[float], src: str, field: str | None) -> None:
    """Refuse a schedule longer than :data:`MAX_HOLD_S` in all (before it is sampled)."""
    total = sum(holds)
    if not total <= MAX_HOLD_S:
        raise ConfigError(src, field, f"the schedule would last {total:g} s; at most "
                          f"{MAX_HOLD_S:g} s in all")  # fmt: skip


def check_heights(levels: list[Any], src: str, field: str, start: int = 0) -> list[float]:
    """Heights as floats, each a finite number the controller accepts as a setpoint.

    ``field`` formats the entry's name from its index (``"levels[{}]"``).
    """
    out = []
    for i, v in enumerate(levels, start):
        if isinstance(v, bool) or not isinstance(v, int | float) or not (
            MIN_RANGE_M <= v <= MAX_RANGE_M
        ):
            raise ConfigError(src, field.format(i), f"must be a number in [{MIN_RANGE_M}, "
                              f"{MAX_RANGE_M}] m (the controller's valid setpoints), got {v!r}")
        out.append(float(v))
    return out


def load_schedule_file(path: str | Path, dt: float = DT_S) -> Schedule:
    """Read a ``steps: [{altitude_m, hold_s}, ...]`` YAML file; errors name file and field."""
    src = str(path)
    data: Any = read_yaml(Path(path))
    if not isinstance(data, dict) or not isinstance(data.get("steps"), list) or not data["steps"]:
        raise ConfigError(src, "steps", "expected a non-empty list of {altitude_m, hold_s}")
    levels, holds = [], []
    for i, step in enumerate(data["steps"]):
        if not isinstance(step, dict) or set(step) != {"altitude_m", "hold_s"}:
            raise ConfigError(src, f"steps[{i}]", "expected exactly altitude_m and hold_s")
        levels += check_heights([step["altitude_m"]], src, "steps[{}].altitude_m", i)
        v = step["hold_s"]
        if isinstance(v, bool) or not isinstance(v, int | float) or not dt <= v <= MAX_HOLD_S:
            raise ConfigError(src, f"steps[{i}].hold_s",
                              f"must be a number in [{dt}, {MAX_HOLD_S:g}] s, got {v!r}")
        holds.append(float(v))
    check_length(holds, src, "steps")
    return step_schedule(levels, holds, dt=dt)


def build_schedule(values: dict[str, Any]) -> Schedule:
    """The schedule the parameter values describe."""
    kind = values["schedule"]
    if kind == "steps":
        levels = check_heights(list(values["levels"]), PARAMS_SOURCE, "levels[{}]")
        check_length([values["hold_s"]] * len(levels), PARAMS_SOURCE, "levels x hold_s")
        return step_schedule(levels, values["hold_s"], dt=DT_S)
    if kind == "random":
        return random_schedule(values["duration_s"], seed=values["seed"], dt=DT_S)
    if kind == "file":
        if not values["file"]:
            raise ConfigError("file", None, "schedule 'file' needs the file parameter")
        with named_file("file", values["file"]):  # last resort: a loader surprise names it
            return load_schedule_file(values["file"])
    raise ConfigError("schedule", None, f"{kind!r} is not one of {', '.join(KINDS)}")


class SetpointNode(Node):
    """Samples a :class:`Schedule` on a timer and publishes the height when it changes."""

    def __init__(self, **kwargs) -> None:
        super().__init__("setpoint", **kwargs)
        try:
            self.values = {
                "schedule": declare(self, "schedule", "steps", "Source.", choices=KINDS),
                "levels": declare(self, "levels", [0.5, 1.0, 1.5], "Heights for steps, m."),
                "hold_s": declare(self, "hold_s", PAPER_HOLD_S, "Hold per height, s.",
                                  low=DT_S, high=MAX_HOLD_S),
                "duration_s": declare(self, "duration_s", 300.0, "Random schedule length, s.",
                                      low=DT_S, high=MAX_HOLD_S),
                "seed": declare(self, "seed", 0, "Random schedule seed.", low=0, high=2**31 - 1),
                "file": declare(self, "file", "", "Schedule YAML for schedule:=file."),
            }
            self.repeat: bool = declare(self, "repeat", False, "Restart at the end.")
        except ParameterException as exc:
            raise ConfigError(PARAMS_SOURCE, None, str(exc)) from exc
        self.schedule = build_schedule(self.values)
        self._pending: Schedule | None = None
        self.t0: float | None = None
        self._last_now, self._base = -float("inf"), ""
        """The schedule clock's last reading and name (:meth:`_now`)."""
        self.current: float | None = None
        self.finished = False
        self.pub = self.create_publisher(Float64, SETPOINT_TOPIC, SETPOINT_QOS)
        self.timer = Ticker(self, DT_S, self.tick)
        add_parameter_callbacks(self, self.validate, self.apply)
        self.diagnostics = Diagnostics(self, self.status, timer=False)  # published by tick
        self._publish(float(self.schedule.reference[0]))
        self.get_logger().info(
            f"{self.values['schedule']} schedule, {self.schedule.duration_s:g} s, heights "
            + ", ".join(f"{x:.2f}" for x in self.schedule.levels)
            + " m"
        )

    def _publish(self, value: float) -> None:
        if value != self.current:
            self.current = value
            self.pub.publish(Float64(data=value))

    def _now(self) -> tuple[str, float]:
        """The schedule's clock: (name, seconds). Simulated time with ``use_sim_time``, else
        the steady clock: a schedule is durations, and a step of the system clock (NTP on a
        Pi without a real-time clock) skipped it to its end (forward) or held its first
        height (back)."""
        sim = bool(getattr(self.get_clock(), "ros_time_is_active", False))
        return ("sim" if sim else "steady"), elapsed_s(self)

    def tick(self) -> None:
        base, now = self._now()
        if self.t0 is not None and (now < self._last_now or base != self._base):
            # Simulated time went back (a restarted simulation, a looped bag), or the clock
            # switched: restart the schedule, as the diagnostics and the ticker do; kept, it
            # held the first height until the new clock passed the old start (2026-12-17).
            self.get_logger().info(
                f"clock went back ({self._last_now:.2f} -> {now:.2f} s) or changed; "
                "schedule restarting"
            )  # fmt: skip
            self.t0, self.finished = None, False
        self._last_now, self._base = now, base
        if self.t0 is None:
            self.t0 = now
        t = now - self.t0
        duration = self.schedule.duration_s
        if t >= duration:
            if self.repeat:
                self.t0 += duration * (t // duration)
                t = now - self.t0
            elif not self.finished:
                self.finished = True
                self.get_logger().info(f"schedule finished; holding {self.current} m")
        self._publish(self.schedule.at(t))
        self.diagnostics.maybe_publish()

    def validate(self, params: list[Parameter]):
        """On-set: build the schedule a change asks for; any failure refuses the change."""
        self._pending = None  # a candidate of a change refused later must never be swapped in
        new = {p.name: p.value for p in params if p.name in SCHEDULE_PARAMS}
        if not new:
            return accept()
        try:
            self._pending = build_schedule({**self.values, **new})
        except BlimpSnnError as exc:
            return refuse(str(exc))
        except Exception as exc:  # last resort: the running schedule stays
            return refuse_unexpected(self, params, exc)
        return accept()

    def apply(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name in SCHEDULE_PARAMS:
                self.values[p.name] = p.value
            elif p.name == "repeat":
                self.repeat = p.value
        if self._pending is not None:
            self.schedule, self._pending = self._pending, None
            self.t0, self.finished = None, False
            self.get_logger().info("schedule replaced; restarting")

    def status(self):
        t = 0.0 if self.t0 is None else self._now()[1] - self.t0
        values = dict(
            schedule=self.values["schedule"],
            setpoint_m=self.current,
            elapsed_s=round(t, 1),
            duration_s=self.schedule.duration_s,
        )
        return OK, "finished, holding" if self.finished else "running", values


def main(args: list[str] | None = None) -> int:
    return run(SetpointNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
