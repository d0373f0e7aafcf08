"""Physical constants of the simulated blimp and the loader of ``params/blimp.yaml``.

Every constant is a dataclass field whose metadata carries its valid range, so the same
check guards the YAML file and programmatic variations (``dataclasses.replace``). The
values themselves live only in ``params/blimp.yaml``; ``docs/plant.md`` says how each was
chosen.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import reprlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.inputs import is_finite_number, read_yaml

GRAVITY_MPS2 = 9.81
GRAM_FORCE_N = 1e-3 * GRAVITY_MPS2
"""One gram-force in newtons: buoyancy and forces are stated in grams-force."""


def _f(lo: float, hi: float, *, integer: bool = False, nullable: bool = False) -> Any:
    """A required numeric field valid in [lo, hi]."""
    return field(metadata={"range": (lo, hi), "integer": integer, "nullable": nullable})


def _check(obj: Any) -> None:
    """Raise ConfigError(class name, field, ...) for a value outside its declared range."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if v is None and f.metadata["nullable"]:
            continue
        lo, hi = f.metadata["range"]
        if not is_finite_number(v):
            problem = f"must be a finite number, got {reprlib.repr(v)}"
            raise ConfigError(type(obj).__name__, f.name, problem)
        if f.metadata["integer"] and float(v) != int(v):
            raise ConfigError(type(obj).__name__, f.name, f"must be a whole number, got {v!r}")
        if not lo <= v <= hi:
            raise ConfigError(type(obj).__name__, f.name, f"{v} is outside [{lo}, {hi}]")


@dataclass(frozen=True)
class ActuatorParams:
    """Motor path: deadzone, saturation, servo reversal, motor lag, thrust law."""

    thrust_max_n: float = _f(1e-3, 10.0)
    """Vertical thrust of both rotors at full command, N."""
    thrust_exponent: float = _f(0.5, 3.0)
    """n in F = F_max (V / u_max)^n (2 = propeller law)."""
    motor_time_constant_s: float = _f(0.0, 5.0)
    """First-order lag of the effective motor voltage, s (0 = none)."""
    servo_reversal_time_s: float = _f(0.0, 10.0)
    """Duration of the servo's 180-degree turn, s (0 = instant)."""
    deadzone_v: float = _f(0.0, 3.3)
    """|u| below this gives no thrust, V."""
    u_max_v: float = _f(0.1, 24.0)
    """Command saturation, V."""

    def __post_init__(self) -> None:
        _check(self)
        if not self.deadzone_v < self.u_max_v:  # (else no command ever gives thrust)
            raise ConfigError(type(self).__name__, "deadzone_v",
                              f"{self.deadzone_v} must be below u_max_v ({self.u_max_v}): no "
                              "command would give thrust")  # fmt: skip


@dataclass(frozen=True)
class DynamicsParams:
    """Vertical rigid-body dynamics: m_eff h'' = F - c1 v - c2 v|v| + F_b + F_air + F_dist."""

    mass_kg: float = _f(0.01, 10.0)
    """Physical mass: hardware, envelope and helium, kg."""
    added_mass_kg: float = _f(0.0, 10.0)
    """Air accelerated with the envelope in vertical motion, kg."""
    drag_linear_n_per_mps: float = _f(0.0, 10.0)
    """c1, N/(m/s)."""
    drag_quadratic_n_per_mps2: float = _f(0.0, 10.0)
    """c2, N/(m/s)^2."""
    net_buoyancy_g: float = _f(-100.0, 100.0)
    """Net lift in grams-force (negative: heavier than air); set by the buoyancy preset."""
    air_current_sigma_n: float = _f(0.0, 1.0)
    """Stationary std of the random air-current force (Ornstein-Uhlenbeck), N; 0 = still air."""
    air_current_tau_s: float = _f(0.1, 1000.0)
    """Correlation time of the air-current force, s."""
    floor_m: float = _f(-10.0, 10.0)
    """Lowest altitude (the floor), m."""
    ceiling_m: float | None = _f(0.0, 100.0, nullable=True)
    """Highest altitude (the ceiling), m; null for none."""
    substep_s: float = _f(1e-4, 0.05)
    """Internal integration step, s (the command is held for the control period)."""

    def __post_init__(self) -> None:
        _check(self)
        if self.ceiling_m is not None and self.ceiling_m <= self.floor_m:
            raise ConfigError("DynamicsParams", "ceiling_m", "must be above floor_m")

    @property
    def effective_mass_kg(self) -> float:
        """m_eff = mass + added mass, kg."""
        return self.mass_kg + self.added_mass_kg

    @property
    def net_buoyancy_n(self) -> float:
        """Net buoyancy force, N (positive up)."""
        return self.net_buoyancy_g * 1e-3 * GRAVITY_MPS2  # (this order: the shipped runs)


@dataclass(frozen=True)
class LidarParams:
    """TFmini S model: Gaussian noise, quantisation, range limits, delay."""

    noise_sigma_m: float = _f(0.0, 1.0)
    """Standard deviation of the Gaussian noise, m."""
    resolution_m: float = _f(0.0, 1.0)
    """Quantisation step of the reading, m (0 = none)."""
    min_range_m: float = _f(0.0, 100.0)
    """Readings below this are clipped to it, m."""
    max_range_m: float = _f(0.01, 100.0)
    """Readings above this are clipped to it, m."""
    delay_samples: int = _f(0, 100, integer=True)
    """Extra control samples between measuring and delivering a reading."""

    def __post_init__(self) -> None:
        _check(self)
        if self.max_range_m <= self.min_range_m:
            raise ConfigError("LidarParams", "max_range_m", "must be above min_range_m")


@dataclass(frozen=True)
class BlimpParams:
    """All constants of one simulated blimp, with the buoyancy preset already applied."""

    actuator: ActuatorParams
    dynamics: DynamicsParams
    lidar: LidarParams
    buoyancy: str
    """Name of the buoyancy preset applied to ``dynamics.net_buoyancy_g``."""


_SECTIONS = {"actuator": ActuatorParams, "dynamics": DynamicsParams, "lidar": LidarParams}


def load_blimp_params(path: str | Path | None = None, buoyancy: str | None = None) -> BlimpParams:
    """Read and validate ``params/blimp.yaml`` (or ``path``), applying a buoyancy preset.

    ``buoyancy`` names a preset under ``buoyancy.presets``; None takes
    ``buoyancy.default``. Missing, unknown, non-numeric or out-of-range entries raise
    :class:`ConfigError` naming the file and the dotted field.
    """
    if path is None:
        from blimp_snn_core.resources import param_file

        path = param_file("blimp.yaml")
    src = str(path)
    data = _read_mapping(Path(path))
    _no_unknown(data, {*_SECTIONS, "buoyancy"}, src, "")
    bsec = _section(data, "buoyancy", src)
    _no_unknown(bsec, {"default", "presets"}, src, "buoyancy.")
    presets = _section(bsec, "presets", src, "buoyancy.")
    name = buoyancy if buoyancy is not None else bsec.get("default")
    if name is None:
        raise ConfigError(src, "buoyancy.default", "missing")
    # a list or mapping (unhashable) is no preset name; YAML keys may mix str and int
    if not isinstance(name, str | int | float) or name not in presets:
        field_name = "buoyancy" if buoyancy is not None else "buoyancy.default"
        have = sorted(map(str, presets))
        raise ConfigError(src, field_name, f"unknown preset {reprlib.repr(name)}; have {have}")
    preset = _section(presets, str(name), src, "buoyancy.presets.")
    _no_unknown(preset, {"net_buoyancy_g"}, src, f"buoyancy.presets.{name}.")
    built: dict[str, Any] = {}
    for sec_name, cls in _SECTIONS.items():
        sec = dict(_section(data, sec_name, src))
        if sec_name == "dynamics":
            if "net_buoyancy_g" in sec:
                raise ConfigError(src, "dynamics.net_buoyancy_g", "set it in buoyancy.presets")
            if "net_buoyancy_g" not in preset:
                raise ConfigError(src, f"buoyancy.presets.{name}.net_buoyancy_g", "missing")
            sec["net_buoyancy_g"] = preset["net_buoyancy_g"]
        built[sec_name] = _build(cls, sec, src, sec_name)
    return BlimpParams(buoyancy=str(name), **built)


@functools.lru_cache(maxsize=8)
def default_blimp_params(buoyancy: str | None = None) -> BlimpParams:
    """The shipped ``params/blimp.yaml`` with a buoyancy preset (cached)."""
    return load_blimp_params(None, buoyancy)


def _read_mapping(path: Path) -> dict[str, Any]:

    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(str(path), None, "expected a mapping of sections")
    return data


def _section(data: dict[str, Any], key: str, src: str, prefix: str = "") -> dict[str, Any]:
    if key not in data:
        raise ConfigError(src, prefix + key, "missing")
    if not isinstance(data[key], dict):
        raise ConfigError(src, prefix + key, "must be a mapping")
    return data[key]


def _no_unknown(data: dict[str, Any], allowed: set[str], src: str, prefix: str) -> None:
    unknown = sorted(set(map(str, data)) - allowed)
    if unknown:
        raise ConfigError(src, prefix + unknown[0], f"unknown field; expected {sorted(allowed)}")


def _build(cls: Any, sec: dict[str, Any], src: str, sec_name: str) -> Any:
    """Construct ``cls`` from a YAML section, re-raising its checks against the file."""
    names = [f.name for f in dataclasses.fields(cls)]
    _no_unknown(sec, set(names), src, sec_name + ".")
    for name in names:
        if name not in sec:
            raise ConfigError(src, f"{sec_name}.{name}", "missing")
    try:
        return cls(**{n: sec[n] for n in names})
    except ConfigError as exc:
        raise ConfigError(src, f"{sec_name}.{exc.field}", exc.problem) from exc


START_FROM_STEPS = "--steps (its first level is the start without --h0)"
"""How a refused start names its source when it came from the first setpoint."""


def check_levels_in_room(levels: list[float], params: BlimpParams, source: str = "--steps",
                         ) -> None:  # fmt: skip
    """Refuse a setpoint at or beyond the room's floor or ceiling. Why: the blimp was
    pinned there and the table read healthy (``--steps 0.5,3.0`` in the 3 m room: steady
    state 0.0 cm, no overshoot, on the ceiling for the whole hold), and ``--core`` took
    3.5 m or -0.5 m without a word."""
    floor, ceiling = params.dynamics.floor_m, params.dynamics.ceiling_m
    for x in levels:
        if not (math.isfinite(x) and floor < x and (ceiling is None or x < ceiling)):
            top = "no ceiling" if ceiling is None else f"the ceiling {ceiling:g} m"
            raise ConfigError(source, None, f"setpoint {x:g} m is not inside the room: floor "
                              f"{floor:g} m to {top}")  # fmt: skip


def check_start_altitude(h0: float, params: BlimpParams, source: str = "--h0") -> None:
    """Refuse a start altitude outside the blimp's room: the plant would clamp it silently
    and fly from somewhere else than asked, while the step table reported the asked start
    (the core loop, the ROS loop and the sim node all check; ``source`` names the input:
    ``--h0``, the first ``--steps`` level, the sim's ``initial_altitude_m``)."""
    floor, ceiling = params.dynamics.floor_m, params.dynamics.ceiling_m
    if not (math.isfinite(h0) and floor <= h0 and (ceiling is None or h0 <= ceiling)):
        top = "no ceiling" if ceiling is None else f"the ceiling {ceiling:g} m"
        raise ConfigError(source, None, f"{h0:g} m is outside the room: floor {floor:g} m "
                          f"to {top}")  # fmt: skip
