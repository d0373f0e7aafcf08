"""Open-loop behaviour checks for a net: does it act like the controller it mimics?

A training loss says how close a net came to its targets on its datasets; it does not
say whether the net *is* a PD or an integrator. A net that copies the plateaus of its
training targets (a latch) can score well and still fly badly. These probes drive a
controller open loop with simple error signals whose correct answer is known, and
compare it with the target of its kind (the same target the datasets use,
:func:`blimp_snn_core.dataset.targets`):

* ``pd``: Kp e + Kd de/dt (two-sample derivative, saturated at +-3.3 V);
* ``i``: Ki * integral of e dt, clamped at +-3.3 V (10 motor units).

Probes, and why each is chosen:

* **Held-error map** (e = 0, +-0.05 ... +-1 m, from reset, mean output over the 1 s
  ending at 10 s and at 30 s). A held error is the signal a hovering blimp under a
  steady force gives the controller; the correct answer is a single number (Kp e, or
  Ki e t). 0.05 m is the smallest error the lidar resolves above its noise and
  +-1 m the largest step the paper flies; 10 s shows the settled response, 30 s shows
  whether slow states (adaptive thresholds, recurrence) drift, and for an integral net
  a 20 s rise that a latch cannot fake.
* **Ramp** (-1 -> +1 m over 20 s). Sweeps every error level once without holding any,
  so a net that only recognises its training plateaus shows up; for a PD it also has a
  constant derivative (Kd * 0.1 m/s = 0.46 V), for an integrator a parabola. Error
  figures: MAE, Pearson and the training loss MAE + 1 - Pearson.
* **Memory after a pulse** (e = 0.3 m for 10 s, then 0 for 20 s). The pulse is long
  enough for an integrator to reach a level (0.74 V) well above the 0.1 V deadzone and
  for a PD net's slow states to charge; afterwards a PD must return to ~0 (a PD that
  keeps pushing is a latch) and an integrator must keep its level (one that decays is
  leaky and leaves a steady-state error).
* **Spikes and synaptic operations per tick**, on held steps of both signs (0.1, 0.3,
  1 m and 0, 5 s each), the activity an event-driven chip would see in flight.
  Synaptic operations = spikes x fan-out: an encoding spike reaches 2 hidden neurons
  (pair connectivity) or all of them (full), plus every hidden threshold through W^th
  (IWTA); a hidden spike reaches every hidden neuron through W^r (recurrent) and the
  decoder. Fan-outs are structural (the spec's connections, zero weights included).

Pass/fail, the issue's targets (``required``):

* PD net: the output keeps the sign of every held error with 0.05 <= |e| <= 1 m, at
  10 s and at 30 s.
* Integral net, for e = +0.2 and -0.2 m: at 30 s, 60-140 % of Ki e t; and it keeps
  rising until its clamp: the 10-tick moving mean never drops more than
  :data:`RISE_TOLERANCE_V` below its running maximum, and it rises from 10 s to 30 s by
  at least :data:`MIN_RISE_FRACTION` of the target's rise (without this, a latch that
  jumps to a level and stays there would count as "non-decreasing").

Advisory checks (reported, not part of the exit code): a PD net's held map grows with
e, a PD net's output decays after the pulse and its triangles show derivative action, an
integral net keeps its level after it, and neither pushes beyond the deadzone at e = 0.

Works on anything with ``reset()`` and ``step(error_m) -> volts``: the numpy
:class:`~blimp_snn_core.snn.SNN` and the classic controllers of
:mod:`blimp_snn_core.pid`, which is how the checks themselves are validated. Numpy only.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from blimp_snn_core.dataset import target_gains, targets
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.loss import mae, pearson
from blimp_snn_core.pid import REFERENCE_GAINS, PIDGains
from blimp_snn_core.spec import NET_KINDS, NetSpec

HELD_ERRORS_M: tuple[float, ...] = (
    -1.0, -0.7, -0.5, -0.3, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0,
)  # fmt: skip
"""Held-error grid, m: dense near 0 where a deadzone or a latch's threshold hides."""
HELD_TIMES_S: tuple[float, ...] = (10.0, 30.0)
"""Ends of the averaging windows, s."""
WINDOW_S = 1.0
"""Averaging window, s: 10 ticks, enough to average spike jitter."""
SIGN_MIN_ERROR_M = 0.05
"""PD sign check: errors at least this large must give an output of their sign."""
RAMP = (-1.0, 1.0, 20.0)
"""Ramp probe: start m, end m, duration s."""
PULSE = (0.3, 10.0, 20.0)
"""Pulse probe: amplitude m, duration s, then silence s."""
PULSE_READ_S: tuple[float, ...] = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0)
"""Times after the pulse at which the output is read, s (1 s means ending there)."""
ACTIVITY_LEVELS_M: tuple[float, ...] = (0.1, -0.1, 0.3, -0.3, 1.0, -1.0, 0.0)
ACTIVITY_HOLD_S = 5.0
I_PROBE_M = 0.2
"""Integral check: held error, m (and its negative)."""
I_RATIO = (0.6, 1.4)
"""Integral check: allowed output / (Ki e t) at 30 s."""
RISE_TOLERANCE_V = 0.1
"""Largest drop of the 10-tick moving mean below its running maximum, V (spike jitter)."""
MIN_RISE_FRACTION = 0.5
"""The output must rise from 10 s to 30 s by at least this share of the target's rise."""
PD_DECAY_V = 0.1
"""Advisory: |output| of a PD 2 s or more after the pulse, at most this (the deadzone)."""
PD_GROW_TOLERANCE_V = 0.05
"""Advisory: largest fall of a PD's held map between neighbouring (rising) errors, V."""
I_KEEP = (0.5, 1.5)
"""Advisory: output after the pulse / target level, for an integrator."""
ZERO_V = 0.1
"""Advisory: |output| with e = 0 held from reset, at most this (the motor deadzone); more
is a hidden bias, neither a PD nor an integral term."""
TRIANGLE_M = 0.6
"""Derivative probe: error from 0 up to this and back at a constant speed, m."""
TRIANGLE_SPEEDS: tuple[float, ...] = (0.05, 0.1, 0.2)
"""Speeds of the triangles, m/s: a blimp's approach to its setpoint after 0.3-1 m steps."""
TRIANGLE_LEAD_S = 3.0
"""Zero error before each triangle, s (the net starts from rest)."""
D_MATCH_M = (0.2, 0.5)
"""|e| range where the rising and the falling flank are compared, m (clear of the 0.6 m
apex, whose 2-sample derivative the target smooths, and of the encoders' first levels)."""
D_MIN_FRACTION = 0.4
"""Advisory: a PD's apparent Kd on every triangle at least this share of the target's.
Beside the evolved integral net, the classic PD with 0.5 Kd overshoots 1 m steps by
35-37 cm (PID: 16-18 cm; Kd = 0: 58-76 cm)."""


class Steppable(Protocol):
    def reset(self) -> None: ...

    def step(self, error: float) -> float: ...


@dataclass(frozen=True)
class HeldPoint:
    """Mean output over the window ending at ``time_s`` of a held error, and the target."""

    error_m: float
    time_s: float
    output_v: float
    target_v: float


@dataclass(frozen=True)
class DerivativePoint:
    """Apparent Kd on one error triangle: (rising - falling flank output at the same e)
    / (2 speed), V s/m, as the net and as its target give it."""

    speed_m_s: float
    sign: float
    kd_v_s_m: float
    target_kd_v_s_m: float


@dataclass(frozen=True)
class Response:
    """A probe's whole trace against the target, with the training loss's error figures."""

    name: str
    time_s: np.ndarray
    error_m: np.ndarray
    output_v: np.ndarray
    target_v: np.ndarray
    mae_v: float
    pearson: float
    loss: float
    max_abs_error_v: float


@dataclass(frozen=True)
class PulseMemory:
    """Output after a pulse of error: at the pulse's end and at times after it."""

    amplitude_m: float
    duration_s: float
    level_v: float
    """Mean output over the last second of the pulse."""
    target_level_v: float
    after_s: tuple[float, ...]
    output_v: tuple[float, ...]
    target_v: tuple[float, ...]
    response: Response


@dataclass(frozen=True)
class LayerActivity:
    """Mean (and peak) spikes and synaptic operations per tick of one layer."""

    layer: str
    neurons: int
    fan_out: int
    spikes_per_tick: float
    peak_spikes_per_tick: float
    synops_per_tick: float

    @property
    def rate(self) -> float:
        """Spikes per neuron per tick."""
        return self.spikes_per_tick / self.neurons


@dataclass(frozen=True)
class Check:
    """One pass/fail verdict with what was measured against what was required."""

    name: str
    passed: bool
    required: bool
    detail: str


@dataclass
class BehaviourReport:
    """Everything the probes found for one net (see the module docstring)."""

    kind: str
    source: str
    dt: float
    held: list[HeldPoint]
    ramp: Response
    pulse: PulseMemory
    activity: list[LayerActivity] | None
    checks: list[Check]
    description: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    derivative: list[DerivativePoint] = field(default_factory=list)
    """PD nets: :func:`derivative_map` (empty for integral nets)."""

    @property
    def passed(self) -> bool:
        """Every required check passed (advisory ones do not count)."""
        return all(c.passed for c in self.checks if c.required)

    def held_output(self, error_m: float, time_s: float) -> float:
        """Mean held output at one grid point (KeyError when it is not on the grid)."""
        for p in self.held:
            if np.isclose(p.error_m, error_m) and np.isclose(p.time_s, time_s):
                return p.output_v
        raise KeyError((error_m, time_s))

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (arrays become lists)."""
        return {**_jsonable(dataclasses.asdict(self)), "passed": self.passed}


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


# -- running -------------------------------------------------------------------------


def run(ctl: Steppable, errors: np.ndarray) -> np.ndarray:
    """Reset, then step through ``errors`` (m); the outputs (V)."""
    ctl.reset()
    return np.array([float(ctl.step(float(e))) for e in np.asarray(errors, np.float64)])


def target_of(kind: str, errors: np.ndarray, gains: PIDGains = REFERENCE_GAINS) -> np.ndarray:
    """The target controller of a net kind on an error signal (the datasets' target)."""
    _check_kind(kind)
    return targets(kind, np.asarray(errors, np.float64), gains)


def _check_kind(kind: str) -> None:
    if kind not in NET_KINDS:
        raise ConfigError("behaviour", "kind", f"{kind!r} is not one of {NET_KINDS}")


def _ticks(seconds: float, dt: float) -> int:
    return round(seconds / dt)


def _window_mean(x: np.ndarray, end_s: float, dt: float, window_s: float = WINDOW_S) -> float:
    """Mean over the window ending at ``end_s``; tick k's output is at t = (k + 1) dt. At
    least one tick: a window shorter than the net's dt (a 0.5 s read of a 1 s net) was an
    empty mean, NaN and a numpy warning."""
    end = _ticks(end_s, dt)
    return float(np.mean(x[max(0, end - max(1, _ticks(window_s, dt))) : end]))


def _response(name: str, e: np.ndarray, u: np.ndarray, target: np.ndarray, dt: float) -> Response:
    return Response(
        name=name,
        time_s=dt * np.arange(1, e.size + 1),
        error_m=e,
        output_v=u,
        target_v=target,
        mae_v=float(mae(u, target)),
        pearson=float(pearson(u, target)),
        loss=float(mae(u, target) + 1.0 - pearson(u, target)),
        max_abs_error_v=float(np.max(np.abs(u - target))),
    )


# -- probes ----------------------------------------------------------------------------


def held_traces(
    ctl: Steppable,
    kind: str,
    errors_m: tuple[float, ...] = HELD_ERRORS_M,
    duration_s: float = max(HELD_TIMES_S),
    *,
    dt: float = 0.1,
    gains: PIDGains = REFERENCE_GAINS,
) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    """Output and target traces of each held error, from reset: {e: (output, target)}."""
    n = _ticks(duration_s, dt)
    out = {}
    for e in errors_m:
        sig = np.full(n, float(e))
        out[float(e)] = (run(ctl, sig), target_of(kind, sig, gains))
    return out


def held_map(
    traces: dict[float, tuple[np.ndarray, np.ndarray]],
    times_s: tuple[float, ...] = HELD_TIMES_S,
    *,
    dt: float = 0.1,
) -> list[HeldPoint]:
    """The held-error map from :func:`held_traces`: one point per (time, error)."""
    return [
        HeldPoint(e, t, _window_mean(u, t, dt), _window_mean(tg, t, dt))
        for t in times_s
        for e, (u, tg) in traces.items()
    ]


def ramp_response(
    ctl: Steppable,
    kind: str,
    ramp: tuple[float, float, float] = RAMP,
    *,
    dt: float = 0.1,
    gains: PIDGains = REFERENCE_GAINS,
) -> Response:
    """Error ramping linearly from ``ramp[0]`` to ``ramp[1]`` m over ``ramp[2]`` s."""
    e = np.linspace(ramp[0], ramp[1], _ticks(ramp[2], dt))
    return _response("ramp", e, run(ctl, e), target_of(kind, e, gains), dt)


def triangle(speed: float, amp: float = TRIANGLE_M, lead_s: float = TRIANGLE_LEAD_S,
             dt: float = 0.1) -> np.ndarray:  # fmt: skip
    """Error 0 for ``lead_s``, to ``amp`` at ``speed`` m/s and back to 0 (m; amp's sign)."""
    n_up = round(abs(amp) / speed / dt)
    up = np.arange(1, n_up + 1) * (amp / n_up)
    return np.concatenate([np.zeros(round(lead_s / dt)), up, up[-2::-1], [0.0]])


def derivative_gain(u: np.ndarray, e: np.ndarray, speed: float,
                    band: tuple[float, float] = D_MATCH_M) -> np.ndarray:  # fmt: skip
    """Apparent Kd of outputs ``u`` (..., T) on a :func:`triangle` ``e`` (T,): the mean of
    u(rising) - u(falling) at equal e with |e| in ``band``, over 2 speed (V s/m).

    For u = Kp e + Kd de/dt this is Kd; a lag L in the net gives Kd - Kp L, so the figure
    is the phase lead the loop gets, which is what damps it."""
    a = int(np.argmax(np.abs(e)))
    i = np.flatnonzero((np.abs(e[:a]) >= band[0] - 1e-12) & (np.abs(e[:a]) <= band[1] + 1e-12))
    diff = (u[..., i] - u[..., 2 * a - i]).mean(axis=-1)
    return diff * np.sign(e[a]) / (2.0 * speed)


def derivative_map(
    ctl: Steppable, kind: str = "pd", speeds: Sequence[float] = TRIANGLE_SPEEDS, *,
    dt: float = 0.1, gains: PIDGains = REFERENCE_GAINS,
) -> list[DerivativePoint]:  # fmt: skip
    """Apparent Kd of a controller on error triangles of both signs at each speed."""
    pts = []
    for v in speeds:
        for sign in (1.0, -1.0):
            e = triangle(v, sign * TRIANGLE_M, dt=dt)
            kd = float(derivative_gain(run(ctl, e), e, v))
            kd_t = float(derivative_gain(target_of(kind, e, gains), e, v))
            pts.append(DerivativePoint(v, sign, kd, kd_t))
    return pts


def pulse_memory(
    ctl: Steppable,
    kind: str,
    pulse: tuple[float, float, float] = PULSE,
    after_s: tuple[float, ...] = PULSE_READ_S,
    *,
    dt: float = 0.1,
    gains: PIDGains = REFERENCE_GAINS,
) -> PulseMemory:
    """Error ``pulse[0]`` m for ``pulse[1]`` s, then 0 for ``pulse[2]`` s."""
    amp, on_s, off_s = pulse
    e = np.concatenate([np.full(_ticks(on_s, dt), amp), np.zeros(_ticks(off_s, dt))])
    resp = _response("pulse", e, run(ctl, e), target_of(kind, e, gains), dt)
    # Readings after the pulse: 1 s means, shorter just after it (not reaching back into it).
    reads_u, reads_t = [], []
    for a in after_s:
        w = min(WINDOW_S, a)
        reads_u.append(_window_mean(resp.output_v, on_s + a, dt, w))
        reads_t.append(_window_mean(resp.target_v, on_s + a, dt, w))
    return PulseMemory(
        amplitude_m=amp,
        duration_s=on_s,
        level_v=_window_mean(resp.output_v, on_s, dt),
        target_level_v=_window_mean(resp.target_v, on_s, dt),
        after_s=tuple(after_s),
        output_v=tuple(reads_u),
        target_v=tuple(reads_t),
        response=resp,
    )


def fan_outs(spec: NetSpec) -> dict[str, int]:
    """Synaptic operations one spike of each layer causes (structural connections)."""
    enc = (2 if spec.connectivity == "pair" else spec.n_hid) + (spec.n_hid if spec.adaptive else 0)
    hid = (spec.n_hid if spec.recurrent else 0) + 1
    return {"encoding": enc, "hidden": hid}


def spike_activity(
    net: Any,
    levels_m: tuple[float, ...] = ACTIVITY_LEVELS_M,
    hold_s: float = ACTIVITY_HOLD_S,
    *,
    dt: float = 0.1,
) -> list[LayerActivity] | None:
    """Spikes and synaptic operations per tick on held steps; None without spike vectors.

    Needs ``net.spec`` (a :class:`NetSpec`) and the spike vectors ``net.s_enc`` and
    ``net.s_hid`` of the last step (as :class:`~blimp_snn_core.snn.SNN` has).
    """
    if not all(hasattr(net, a) for a in ("spec", "s_enc", "s_hid")):
        return None
    spec: NetSpec = net.spec
    e = np.repeat(np.asarray(levels_m, np.float64), _ticks(hold_s, dt))
    counts = np.zeros((e.size, 2))
    net.reset()
    for k, ek in enumerate(e.tolist()):
        net.step(ek)
        counts[k] = (np.count_nonzero(net.s_enc), np.count_nonzero(net.s_hid))
    fo = fan_outs(spec)
    return [
        LayerActivity(
            layer=name,
            neurons=n,
            fan_out=fo[name],
            spikes_per_tick=float(counts[:, j].mean()),
            peak_spikes_per_tick=float(counts[:, j].max()),
            synops_per_tick=float(counts[:, j].mean() * fo[name]),
        )
        for j, (name, n) in enumerate((("encoding", spec.n_enc), ("hidden", spec.n_hid)))
    ]


# -- checks ----------------------------------------------------------------------------


def _fmt_e(values: list[float]) -> str:
    return ", ".join(f"{v:+g}" for v in values)


def pd_checks(held: list[HeldPoint], pulse: PulseMemory,
              derivative: Sequence[DerivativePoint] = ()) -> list[Check]:  # fmt: skip
    """Sign of every held error (required); growth with e, decay after a pulse and
    derivative action (advisory)."""
    checks = []
    for t in sorted({p.time_s for p in held}):
        pts = [p for p in held if p.time_s == t and abs(p.error_m) >= SIGN_MIN_ERROR_M - 1e-12]
        bad = [p for p in pts if not p.output_v * np.sign(p.error_m) > 0.0]
        detail = (
            f"output has the sign of e for every held |e| >= {SIGN_MIN_ERROR_M:g} m at {t:g} s"
            if not bad
            else f"wrong sign or zero at {t:g} s for e = {_fmt_e([p.error_m for p in bad])} m"
        )
        checks.append(Check(f"pd_sign_{t:g}s", not bad, True, detail))
    t0 = min(p.time_s for p in held)
    pts = sorted((p for p in held if p.time_s == t0), key=lambda p: p.error_m)
    falls = [
        (a.error_m, b.error_m)
        for a, b in itertools.pairwise(pts)
        if b.output_v < a.output_v - PD_GROW_TOLERANCE_V
    ]
    checks.append(
        Check(
            "pd_grows",
            not falls,
            False,
            f"held map at {t0:g} s rises with e"
            if not falls
            else "held map falls between e = "
            + ", ".join(f"{a:+g}..{b:+g}" for a, b in falls)
            + " m",
        )
    )
    late = [(a, u) for a, u in zip(pulse.after_s, pulse.output_v, strict=True) if a >= 2.0]
    worst = max((abs(u) for _, u in late), default=0.0)
    checks.append(
        Check(
            "pd_pulse_decays",
            worst <= PD_DECAY_V,
            False,
            f"|output| >= 2 s after the pulse at most {worst:.3f} V "
            f"({'<=' if worst <= PD_DECAY_V else '>'} {PD_DECAY_V:g} V)",
        )
    )
    if derivative:
        ratio = min(p.kd_v_s_m / p.target_kd_v_s_m for p in derivative)
        checks.append(
            Check(
                "pd_damps",
                ratio >= D_MIN_FRACTION,
                False,
                f"apparent Kd on the triangles at least {ratio:.0%} of the target's "
                f"({'>=' if ratio >= D_MIN_FRACTION else '<'} {D_MIN_FRACTION:.0%})",
            )
        )
    return checks


def zero_check(held: list[HeldPoint]) -> Check:
    """Advisory, both kinds: no output beyond the deadzone while e = 0 is held from reset."""
    pts = [p for p in held if p.error_m == 0.0]
    worst = max((abs(p.output_v) for p in pts), default=0.0)
    return Check("zero_at_rest", worst <= ZERO_V, False,
                 f"|output| with e = 0 held at most {worst:.3f} V "
                 f"({'<=' if worst <= ZERO_V else '>'} {ZERO_V:g} V)")  # fmt: skip


def _moving_mean(x: np.ndarray, n: int = 10) -> np.ndarray:
    c = np.cumsum(np.concatenate([[0.0], x]))
    return (c[n:] - c[:-n]) / n


def integral_hold_checks(
    error_m: float,
    output: np.ndarray,
    target: np.ndarray,
    *,
    dt: float = 0.1,
    gains: PIDGains = REFERENCE_GAINS,
    at_s: float = 30.0,
    rise_from_s: float = 10.0,
) -> list[Check]:
    """Magnitude at ``at_s`` and "keeps rising" for one held error (sign-normalised)."""
    s = float(np.sign(error_m))
    u, tg = s * output, s * target
    got, want = _window_mean(u, at_s, dt), _window_mean(tg, at_s, dt)
    ratio = got / want if want else float("nan")
    lo, hi = I_RATIO
    ok_mag = bool(lo <= ratio <= hi)
    name = f"e={error_m:+g}"
    mag = Check(
        f"i_level_{name}",
        ok_mag,
        True,
        f"{at_s:g} s at e = {error_m:+g} m: {s * got:+.3f} V = {100 * ratio:.0f} % of "
        f"Ki e t = {s * want:+.3f} V (need {100 * lo:.0f}-{100 * hi:.0f} %)",
    )
    mm = _moving_mean(u[: _ticks(at_s, dt)])
    clamp = 0.95 * gains.i_clamp
    reached = np.flatnonzero(mm >= clamp)
    upto = mm[: reached[0] + 1] if reached.size else mm
    drawdown = float(np.max(np.maximum.accumulate(upto) - upto))
    rise = _window_mean(u, at_s, dt) - _window_mean(u, rise_from_s, dt)
    want_rise = _window_mean(tg, at_s, dt) - _window_mean(tg, rise_from_s, dt)
    at_clamp = bool(reached.size) and reached[0] < _ticks(rise_from_s, dt)
    ok_rise = drawdown <= RISE_TOLERANCE_V and (at_clamp or rise >= MIN_RISE_FRACTION * want_rise)
    rising = Check(
        f"i_rising_{name}",
        bool(ok_rise),
        True,
        f"e = {error_m:+g} m: moving mean falls at most {drawdown:.3f} V below its peak "
        f"(<= {RISE_TOLERANCE_V:g}); rises {rise:+.3f} V from {rise_from_s:g} to {at_s:g} s "
        f"(need >= {MIN_RISE_FRACTION * want_rise:.3f} V"
        + (", clamp reached" if at_clamp else "")
        + ")",
    )
    return [mag, rising]


def integral_pulse_check(pulse: PulseMemory) -> Check:
    """Advisory: an integrator keeps the level it reached once the error returns to 0."""
    ratios = [u / pulse.target_level_v for u in pulse.output_v] if pulse.target_level_v else []
    lo, hi = I_KEEP
    ok = bool(ratios) and all(lo <= r <= hi for r in ratios)
    shown = ", ".join(f"{100 * r:.0f}" for r in ratios)
    return Check(
        "i_pulse_keeps",
        ok,
        False,
        f"after the pulse: {shown} % of the target level {pulse.target_level_v:.3f} V "
        f"(need {100 * lo:.0f}-{100 * hi:.0f} %)",
    )


# -- the whole report ------------------------------------------------------------------


def inspect_controller(
    ctl: Steppable,
    kind: str,
    *,
    dt: float = 0.1,
    gains: PIDGains = REFERENCE_GAINS,
    source: str = "",
    description: str = "",
) -> BehaviourReport:
    """Run every probe and check on a controller of a net kind (``"pd"`` or ``"i"``)."""
    _check_kind(kind)
    if not np.isclose(gains.dt, dt):
        gains = dataclasses.replace(gains, dt=dt)
    errors = HELD_ERRORS_M
    if kind == "i":  # the integral checks need both probe signs on the grid
        errors = tuple(sorted({*errors, I_PROBE_M, -I_PROBE_M}))
    traces = held_traces(ctl, kind, errors, max(HELD_TIMES_S), dt=dt, gains=gains)
    held = held_map(traces, HELD_TIMES_S, dt=dt)
    ramp = ramp_response(ctl, kind, dt=dt, gains=gains)
    pulse = pulse_memory(ctl, kind, dt=dt, gains=gains)
    activity = spike_activity(ctl, dt=dt)
    derivative = derivative_map(ctl, kind, dt=dt, gains=gains) if kind == "pd" else []
    if kind == "pd":
        checks = pd_checks(held, pulse, derivative)
    else:
        checks = []
        for e in (I_PROBE_M, -I_PROBE_M):
            u, tg = traces[e]
            checks += integral_hold_checks(e, u, tg, dt=dt, gains=gains)
        checks.append(integral_pulse_check(pulse))
    checks.append(zero_check(held))
    return BehaviourReport(
        kind=kind,
        source=source,
        dt=dt,
        held=held,
        ramp=ramp,
        pulse=pulse,
        activity=activity,
        checks=checks,
        description=description,
        derivative=derivative,
    )


def inspect_file(path: str | Path) -> BehaviourReport:
    """Load a controller file (ControllerFileError when bad) and inspect its net."""
    from blimp_snn_core.netfile import ControllerFile

    cf = ControllerFile.load(path)
    s = cf.spec
    desc = (
        f"{cf.net.upper()} net, {s.hidden} hidden, {s.connectivity} connectivity, "
        f"{s.n_enc} + {s.n_hid} neurons, dt {cf.dt:g} s"
    )
    return inspect_controller(cf.build(), cf.net, dt=cf.dt, source=str(path), description=desc)


# -- presentation ----------------------------------------------------------------------


def _target_text(kind: str, gains: PIDGains) -> str:
    if kind == "pd":
        g = target_gains("pd", gains)
        return (
            f"Kp e + Kd de/dt (Kp {g.kp:.3g} V/m, Kd {g.kd:.3g} V s/m, "
            f"{g.derivative_window}-sample derivative, saturated +-{g.u_max:g} V)"
        )
    return f"Ki * integral of e dt (Ki {gains.ki:.4g} V/(m s), clamped +-{gains.i_clamp:g} V)"


def format_report(r: BehaviourReport, gains: PIDGains = REFERENCE_GAINS) -> str:
    """A readable table of every probe and check."""
    lines = [f"{r.source or 'controller'}: {r.description or r.kind.upper() + ' net'}"]
    lines.append(f"target: {_target_text(r.kind, gains)}")
    times = sorted({p.time_s for p in r.held})
    errs = sorted({p.error_m for p in r.held})
    lines.append("")
    lines.append(f"Held error, mean output over the {WINDOW_S:g} s ending at t (V):")
    head = "   e (m) | " + " | ".join(f"{f'{t:g} s':>7} {'target':>7}" for t in times)
    lines += [head, "-" * len(head)]
    for e in errs:
        cells = []
        for t in times:
            p = next(p for p in r.held if p.error_m == e and p.time_s == t)
            cells.append(f"{p.output_v:+7.3f} {p.target_v:+7.3f}")
        lines.append(f"{e:+8.2f} | " + " | ".join(cells))
    rp = r.ramp
    lines.append("")
    lines.append(
        f"Ramp {rp.error_m[0]:+g} -> {rp.error_m[-1]:+g} m over {rp.time_s[-1]:g} s: "
        f"MAE {rp.mae_v:.3f} V, Pearson {rp.pearson:.3f}, loss {rp.loss:.3f}, "
        f"max |error| {rp.max_abs_error_v:.3f} V"
    )
    if r.derivative:
        lo, hi = D_MATCH_M
        lines.append(
            f"Triangles 0 -> +-{TRIANGLE_M:g} m -> 0: apparent Kd (rising - falling flank at "
            f"|e| {lo:g}-{hi:g} m, / 2 speed), V s/m:"
        )
        for v in sorted({p.speed_m_s for p in r.derivative}):
            pts = [p for p in r.derivative if p.speed_m_s == v]
            cells = " ".join(f"{'+' if p.sign > 0 else '-'}e {p.kd_v_s_m:+6.2f}" for p in pts)
            lines.append(f"   {v:g} m/s: {cells} (target {pts[0].target_kd_v_s_m:+.2f})")
    pm = r.pulse
    lines.append(
        f"Pulse {pm.amplitude_m:g} m for {pm.duration_s:g} s, then 0: level at its end "
        f"{pm.level_v:+.3f} V (target {pm.target_level_v:+.3f} V); after the pulse:"
    )
    lines.append("   after (s) | " + " ".join(f"{a:>7g}" for a in pm.after_s))
    lines.append("      output | " + " ".join(f"{u:+7.3f}" for u in pm.output_v))
    lines.append("      target | " + " ".join(f"{u:+7.3f}" for u in pm.target_v))
    lines.append("")
    if r.activity is None:
        lines.append("Activity: no spike vectors (not a spiking net)")
    else:
        levels = ", ".join(f"{x:+g}" for x in ACTIVITY_LEVELS_M)
        lines.append(f"Activity on held errors {levels} m, {ACTIVITY_HOLD_S:g} s each:")
        lines.append("   layer    | neurons | spikes/tick (peak) | rate  | fan-out | synops/tick")
        for a in r.activity:
            lines.append(
                f"   {a.layer:<8} | {a.neurons:>7} | {a.spikes_per_tick:>11.2f} "
                f"({a.peak_spikes_per_tick:>4.0f}) | {a.rate:.3f} | {a.fan_out:>7} | "
                f"{a.synops_per_tick:>11.1f}"
            )
        total = sum(a.synops_per_tick for a in r.activity)
        lines.append(f"   total synaptic operations per tick: {total:.1f}")
    lines.append("")
    lines.append("Checks:")
    for c in r.checks:
        verdict = ("PASS" if c.passed else "FAIL") if c.required else ("ok" if c.passed else "warn")
        lines.append(f"   {verdict:<4}  {c.name:<16} {c.detail}")
    req = [c for c in r.checks if c.required]
    failed = sum(not c.passed for c in req)
    lines.append(
        f"Result: {'PASS' if r.passed else 'FAIL'} "
        f"({len(req) - failed} of {len(req)} required checks passed)"
    )
    return "\n".join(lines)


def plot_report(r: BehaviourReport, path: str | Path) -> Path:
    """Held map, ramp and pulse beside their targets, one panel each (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    ax = axes[0]
    for i, t in enumerate(sorted({p.time_s for p in r.held})):
        pts = sorted((p for p in r.held if p.time_s == t), key=lambda p: p.error_m)
        e = [p.error_m for p in pts]
        ax.plot(e, [p.output_v for p in pts], f"C{i}o-", ms=3, label=f"net, {t:g} s")
        ax.plot(e, [p.target_v for p in pts], f"C{i}--", lw=1, label=f"target, {t:g} s")
    ax.set_xlabel("held error (m)")
    ax.set_ylabel("output (V)")
    ax.set_title("held error")
    for ax, resp, title in ((axes[1], r.ramp, "ramp"), (axes[2], r.pulse.response, "pulse")):
        ax.plot(resp.time_s, resp.output_v, "C0", lw=1, label="net")
        ax.plot(resp.time_s, resp.target_v, "k--", lw=1, label="target")
        ax2 = ax.twinx()
        ax2.plot(resp.time_s, resp.error_m, "C2", lw=0.8, alpha=0.6)
        ax2.set_ylabel("error (m)", color="C2")
        ax.set_xlabel("time (s)")
        ax.set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{Path(r.source).name or 'controller'}: {r.description}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
