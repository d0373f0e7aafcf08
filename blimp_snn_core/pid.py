"""Discrete reference PID of the paper, eq. (4), and its PD and I parts.

    u_k = Kp e_k + Kd (e_k - e_{k-1}) / T + Ki sum_{j<=k} T e_j

Gains are in volts-based SI units (Kp V/m, Ki V/(m s), Kd V s/m). The paper and the
authors' code quote them in motor units (1 unit = 0.33 V); :meth:`PIDGains.from_motor_units`
and :func:`load_pid_gains` convert through :mod:`blimp_snn_core.units`, nowhere else.

Choices beyond eq. (4), all documented where they act:

* First sample: e_{-1} = e_0, so the derivative is zero at k = 0. Eq. (4) needs a previous
  error that does not exist at start; taking e_{-1} = 0 would turn the first error (e.g.
  0.5 m from the floor) into a one-sample derivative kick of Kd e_0 / T (23 V at the
  reference gains), which says nothing about the error signal and would dominate a
  training target's first sample.
* ``derivative_window``: 1 is eq. (4) exactly; 2 uses the mean of the last two differences,
  Kd (e_k - e_{k-2}) / (2T), as the authors' target derivative did (halves setpoint kicks
  and sensor-noise gain). Missing past errors are again taken as e_0.
* The integral *term* (Ki sum T e, volts) is clamped to +-i_clamp after every update
  (anti-windup as in the authors' code: +-10 units = 3.3 V), so the clamp does not
  depend on Ki.
* The output is saturated to +-u_max; ``terms`` hold the unsaturated contributions, whose
  sum is the command before saturation.
"""

from __future__ import annotations

import reprlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.inputs import is_finite_number, read_yaml
from blimp_snn_core.units import U_MAX_V, units_to_volts, volts_to_units


@dataclass(frozen=True)
class PIDGains:
    """Gains and limits of eq. (4), volts-based SI units."""

    kp: float
    """Proportional gain, V/m."""
    ki: float
    """Integral gain, V/(m s)."""
    kd: float
    """Derivative gain, V s/m."""
    dt: float = 0.1
    """Sample period T, s (the paper's 10 Hz loop)."""
    i_clamp: float = U_MAX_V
    """Bound on the integral term, V."""
    u_max: float = U_MAX_V
    """Output saturation, V."""
    derivative_window: int = 1
    """1: eq. (4) difference; 2: mean of the last two differences."""

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            if not is_finite_number(getattr(self, name)) or getattr(self, name) < 0:
                raise ConfigError("PIDGains", name, "must be a finite number >= 0")
        for name in ("dt", "i_clamp", "u_max"):
            if not is_finite_number(getattr(self, name)) or getattr(self, name) <= 0:
                raise ConfigError("PIDGains", name, "must be a finite number > 0")
        if self.derivative_window not in (1, 2):
            raise ConfigError("PIDGains", "derivative_window", "must be 1 or 2")

    @classmethod
    def from_motor_units(
        cls,
        kp: float = 9.0,
        ki: float = 0.75,
        kd: float = 14.0,
        *,
        dt: float = 0.1,
        i_clamp: float = 10.0,
        u_max: float = 10.0,
        derivative_window: int = 1,
    ) -> PIDGains:
        """Gains quoted in motor units (the defaults are the paper's reference PID)."""
        return cls(
            kp=units_to_volts(kp),
            ki=units_to_volts(ki),
            kd=units_to_volts(kd),
            dt=dt,
            i_clamp=units_to_volts(i_clamp),
            u_max=units_to_volts(u_max),
            derivative_window=derivative_window,
        )

    def in_motor_units(self) -> dict[str, float]:
        """The gains and limits back in motor units, for comparison with the paper."""
        return {
            "kp": volts_to_units(self.kp),
            "ki": volts_to_units(self.ki),
            "kd": volts_to_units(self.kd),
            "i_clamp": volts_to_units(self.i_clamp),
            "u_max": volts_to_units(self.u_max),
        }


REFERENCE_GAINS = PIDGains.from_motor_units()
"""Kp 9, Ki 0.75, Kd 14 motor units at 10 Hz: 2.97 V/m, 0.2475 V/(m s), 4.62 V s/m."""


class PID:
    """Eq. (4) with optional parts switched off; implements the ``Controller`` protocol.

    ``terms`` holds the enabled parts (``p``, ``i``, ``d``, volts) of the last step.
    """

    def __init__(
        self,
        gains: PIDGains = REFERENCE_GAINS,
        *,
        use_p: bool = True,
        use_i: bool = True,
        use_d: bool = True,
    ) -> None:
        if not (use_p or use_i or use_d):
            raise ConfigError("PID", None, "at least one of use_p, use_i, use_d must be on")
        self.gains = gains
        self.dt = gains.dt
        self._use = {"p": use_p, "i": use_i, "d": use_d}
        self.reset()

    def reset(self) -> None:
        """Zero the integral and forget past errors (the next sample is a first sample)."""
        self._integral = 0.0
        self._past: list[float] = []  # e_{k-1}, e_{k-2} (most recent first)
        self._terms = {name: 0.0 for name, on in self._use.items() if on}

    def step(self, error: float) -> float:
        """One sample of eq. (4): error (m) -> saturated command (V)."""
        g = self.gains
        e = float(error)
        if not self._past:
            self._past = [e, e]  # e_{-1} = e_{-2} = e_0: no derivative kick at start
        terms = self._terms
        if self._use["p"]:
            terms["p"] = g.kp * e
        if self._use["i"]:
            self._integral = min(max(self._integral + g.ki * g.dt * e, -g.i_clamp), g.i_clamp)
            terms["i"] = self._integral
        if self._use["d"]:
            back = self._past[g.derivative_window - 1]
            terms["d"] = g.kd * (e - back) / (g.derivative_window * g.dt)
        self._past = [e, self._past[0]]
        total = sum(terms.values())
        return min(max(total, -g.u_max), g.u_max)

    @property
    def terms(self) -> dict[str, float]:
        """The enabled contributions of the last step, volts, before saturation."""
        return dict(self._terms)


class PD(PID):
    """Eq. (4) without the integral: the paper's PD dataset target."""

    def __init__(self, gains: PIDGains = REFERENCE_GAINS) -> None:
        super().__init__(gains, use_p=True, use_i=False, use_d=True)


class Integral(PID):
    """The integral part of eq. (4) alone: the paper's I dataset target."""

    def __init__(self, gains: PIDGains = REFERENCE_GAINS) -> None:
        super().__init__(gains, use_p=False, use_i=True, use_d=False)


def pid_terms(
    errors: np.ndarray,
    gains: PIDGains = REFERENCE_GAINS,
    *,
    use_p: bool = True,
    use_i: bool = True,
    use_d: bool = True,
) -> dict[str, np.ndarray]:
    """Eq. (4) over a whole recorded error signal, as stepping :class:`PID` would give.

    Returns the enabled terms (``p``, ``i``, ``d``) and ``u`` (their sum saturated to
    +-u_max), each an array shaped like ``errors``. Used to make dataset targets.
    """
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim != 1:
        raise ValueError(f"errors must be one-dimensional, got shape {e.shape}")
    out: dict[str, np.ndarray] = {}
    if e.size == 0:
        names = [n for n, on in (("p", use_p), ("i", use_i), ("d", use_d)) if on]
        return {n: np.zeros(0) for n in [*names, "u"]}
    if use_p:
        out["p"] = gains.kp * e
    if use_i:
        out["i"] = _clamped_cumsum(gains.ki * gains.dt * e, gains.i_clamp)
    if use_d:
        w = gains.derivative_window
        past = np.concatenate([np.full(w, e[0]), e[:-w]])  # e_{k-w}, with e_{<0} = e_0
        out["d"] = gains.kd * (e - past) / (w * gains.dt)
    if not out:
        raise ConfigError("pid_terms", None, "at least one of use_p, use_i, use_d must be on")
    out["u"] = np.clip(sum(out.values()), -gains.u_max, gains.u_max)
    return out


def _clamped_cumsum(x: np.ndarray, bound: float) -> np.ndarray:
    """Running sum clamped to +-bound after every addition (the PID's anti-windup)."""
    s = np.cumsum(x)
    if np.all(np.abs(s) <= bound):
        return s  # the clamp never acted: the plain running sum is exact
    out = np.empty_like(x)
    acc = 0.0
    for k, xk in enumerate(x.tolist()):
        acc = min(max(acc + xk, -bound), bound)
        out[k] = acc
    return out


_PID_FIELDS = ("kp", "ki", "kd", "dt_s", "i_clamp", "u_max", "derivative_window")


def load_pid_gains(path: str | Path | None = None) -> PIDGains:
    """Read reference gains from ``params/pid.yaml`` (or ``path``).

    The file states its units with ``units: motor`` (gains in motor units, converted here
    via :mod:`blimp_snn_core.units`) or ``units: volts``. Every problem raises
    :class:`ConfigError` naming the file and the field.
    """

    from blimp_snn_core.resources import param_file

    p = Path(path) if path is not None else param_file("pid.yaml")
    src = str(p)
    data: Any = read_yaml(p)
    if not isinstance(data, dict):
        raise ConfigError(src, None, "expected a mapping of gain names to numbers")
    # key=str: YAML keys may mix types (``1:`` and ``foo:``), which plain sorted() refuses
    unknown = sorted(set(data) - {"units", *_PID_FIELDS}, key=str)
    if unknown:
        raise ConfigError(
            src, str(unknown[0]), f"unknown field; expected {', '.join(_PID_FIELDS)}"
        )
    units = data.get("units")
    if units not in ("motor", "volts"):
        raise ConfigError(src, "units", "must be 'motor' (1 unit = 0.33 V) or 'volts'")
    values: dict[str, float] = {}
    for name in _PID_FIELDS:
        if name not in data:
            raise ConfigError(src, name, "missing")
        v = data[name]
        if not is_finite_number(v):
            raise ConfigError(src, name, f"must be a finite number, got {reprlib.repr(v)}")
        values[name] = float(v)
    for name in ("kp", "ki", "kd"):
        if values[name] < 0:
            raise ConfigError(src, name, f"must be >= 0, got {values[name]}")
    for name in ("dt_s", "i_clamp", "u_max"):
        if values[name] <= 0:
            raise ConfigError(src, name, f"must be > 0, got {values[name]}")
    if values["derivative_window"] not in (1.0, 2.0):
        raise ConfigError(src, "derivative_window", "must be 1 or 2")
    conv = units_to_volts if units == "motor" else float
    return PIDGains(
        kp=conv(values["kp"]),
        ki=conv(values["ki"]),
        kd=conv(values["kd"]),
        dt=values["dt_s"],
        i_clamp=conv(values["i_clamp"]),
        u_max=conv(values["u_max"]),
        derivative_window=int(values["derivative_window"]),
    )
