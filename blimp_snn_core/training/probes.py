"""Identity cost for evolution: is each net still the controller it stands for?

Closed-loop cost alone does not care which net does what. Measured on evolution runs 1
and 6 (docs/training.md): a pair that flew better than its start had turned its integral
net into a negative proportional term, and the full imitation loss as a counterweight
(paper eq. 5 on the datasets) held the nets too close to the PID's exact output, and
flew worse. This cost asks for less than imitation: the *kind* of response, with the
gain free inside a band, on simple probes that have a known answer (those of
:mod:`blimp_snn_core.behaviour`, batched over the population):

* **PD net**, held errors of both signs, 0.05-1 m, 30 s each from reset. Each 1 s block
  mean from 2 s on must have the sign of e with a margin (:data:`PD_MARGIN_V`), and the
  30 s map must grow with e (a fall between neighbouring errors beyond
  :data:`PD_GROW_SLACK_V` is charged). The gain is not prescribed: the loop may want a
  lower or higher Kp than the imitated PID, and that is the loop's to choose.
  And (v4) error triangles of both signs at 0.05, 0.1 and 0.2 m/s
  (:func:`blimp_snn_core.behaviour.triangle`): the apparent Kd (rising minus falling
  flank at equal e, over twice the speed) must lie within :data:`PD_KD_BAND` x Kd; the
  hinge is charged in volts of the flank difference. Without it the D part is free to
  vanish, and every PD net that imitation and evolution made had none (apparent Kd
  -2.5 to +0.3 V s/m; beside the evolved integral net the classic PD overshoots 1 m
  steps by 58-76 cm with Kd = 0 against 16-18 cm with Kd). The band is wide: the loop
  chooses the damping, the cost only refuses a PD that has lost its D.
* **Integral net**, held errors of +-0.1, +-0.2 and +-0.4 m for 30 s, and pulses of
  +-0.3 m for 10 s followed by 20 s of zero error. Each 1 s block mean from 5 s on must
  lie within +-:data:`I_BAND` of the integrator's answer Ki * integral(e) (clamped at
  +-3.3 V), which asks for a ramp while the error is held and a kept level after it
  (a leaky integrator leaves a steady-state error); and a fall of the 10-tick moving mean
  below its running peak (against the sign of e) while e is held costs its excess over
  :data:`I_DROP_SLACK_V`, and its largest fall per probe its excess over
  :data:`I_DRAWDOWN_SLACK_V` (v5). The *slope* is judged on its own too: the rise over each 5 s
  from 5 s on must be within +-:data:`I_BAND` of the target's rise (zero after a pulse,
  so a leak is charged), because a level inside the band at every time still lets a
  flat net through (measured: evolution run 7's net was 62-72 % of Ki e t at 30 s and
  inside the band, yet it rose only 0.66 V from 10 s to 30 s against the target's
  0.99 V, and barely at all beyond 0.4 m). Three levels, not just the 0.2 m that
  ``blimp-snn inspect`` checks, so the net integrates the errors it meets in flight.
  And at +-0.7 and +-1 m, the sign and the rise only (v3): run 8's net, inside its band
  up to 0.4 m, gave +0.65 V at e = -0.5 m, pushing the blimp further up after every
  upward step (its 1 m steps overshot 55-85 cm against the PID's 22-55).

Opt-in, not part of the definition's version (``odd`` > 0, ``evolve --pd-odd``): the PD net's
held map should be odd, as Kp e is (:func:`pd_odd_cost`).

Both nets (v6): e = 0 held from reset must give |output| <= :data:`ZERO_SLACK_V` in every
1 s block: no hidden bias.

Everything is in volts: mean hinge excess per probe, averaged over the net's probes.
:class:`~blimp_snn_core.training.evolve.ClosedLoopTrainer` adds ``behaviour_weight`` (m/V)
times the sum over the evolved nets to the closed-loop cost (m). A net that passes its
probes costs 0, so the term only acts on nets that stop being what they stand for.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from blimp_snn_core.behaviour import TRIANGLE_M, TRIANGLE_SPEEDS, derivative_gain, triangle
from blimp_snn_core.dataset import target_gains, targets
from blimp_snn_core.population import simulate
from blimp_snn_core.spec import NetSpec

DT = 0.1
HOLD_S = 30.0
BLOCK_S = 1.0
PD_ERRORS_M: tuple[float, ...] = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)
"""Held errors for the PD net, m (each with its negative)."""
PD_FROM_S = 2.0
"""PD sign is judged from this time on, s (the encoder's first spikes)."""
PD_MARGIN_V = 0.05
"""Smallest output of the right sign a PD block mean must give, V."""
PD_GROW_SLACK_V = 0.05
"""Largest fall of the PD's 30 s map between neighbouring errors that is free, V."""
PD_KD_BAND = (0.4, 2.0)
"""Free range of the PD's apparent Kd on the triangles, x the target's Kd."""
I_ERRORS_M: tuple[float, ...] = (0.1, 0.2, 0.4)
"""Held errors for the integral net, m (each with its negative): band, slope and rise."""
I_LARGE_ERRORS_M: tuple[float, ...] = (0.7, 1.0)
"""Larger held errors (each with its negative): sign and rise only. Their target meets the
3.3 V clamp within 13-19 s, beyond what a 40 + 40 net's output reaches, so a band there
would charge the architecture, not the behaviour; but an integrator must never push
against a large error, and must not fall back while it is held."""
I_MARGIN_V = 0.05
"""Smallest output of the right sign an integral block mean must give on the large
errors, from :data:`I_FROM_S` on, V."""
I_PULSE = (0.3, 10.0)
"""Integral pulse probe: amplitude m, duration s; then zero error to HOLD_S."""
I_FROM_S = 5.0
"""The integral band is judged from this time on, s (Ki e t is ~0.1 V before it)."""
I_BAND = 0.4
"""Free band around the integrator's answer, as a fraction of it."""
I_DROP_SLACK_V = 0.1
"""Free fall of the moving mean below its peak while e is held, V (spike jitter)."""
I_DRAWDOWN_SLACK_V = 0.08
"""Free *largest* fall of the moving mean below its peak per held probe, V (v5): the
inspect check allows 0.1 V (``behaviour.RISE_TOLERANCE_V``) for the largest fall, and the
mean-based term above let nets through whose largest fall was 0.13-0.18 V (runs 10, 13);
0.08 leaves the check a margin."""
I_SLOPE_S = 5.0
"""Spacing of the slope check, s."""
ZERO_SLACK_V = 0.1
"""Free |output| of either net while e = 0 is held from reset, V (v6): the motor deadzone.
A net that pushes at zero error carries a hidden bias, not a PD or an integral term:
measured, evolution run 18's integral net gave +0.34-0.38 V at e = 0 (it helps a heavy
blimp and hurts a light one), which nothing charged before v6."""
ODD_SLACK_V = 0.2
"""Free difference between the PD's sign-fixed outputs for +e and -e, V (opt-in term)."""
ODD_FRAC = 0.25
"""Free difference as a fraction of their mean, on top of :data:`ODD_SLACK_V`."""
PD_ODD_VERSION = 1
"""Definition version of :func:`pd_odd_cost` (its constants): part of the identity of a run
that uses it, as :data:`VERSION` is of the rest."""
VERSION = 6
"""Definition version of the identity cost: part of an evolution run's identity, so a
run made under another definition is not resumed under this one."""


@dataclass(frozen=True)
class Probes:
    """One net kind's probe signals (S, T), their targets, and what each block checks."""

    kind: str
    errors: np.ndarray
    targets: np.ndarray
    held: np.ndarray
    """(S, T) True while the probe's error is held non-zero."""
    speeds: tuple[float, ...] = ()
    """PD: speeds of the triangle rows that follow the held rows (each + then -), m/s."""


@cache
def probes(kind: str) -> Probes:
    """The probe set of a net kind (cached: the same arrays every generation)."""
    n = round(HOLD_S / DT)
    rows = []
    speeds: tuple[float, ...] = ()
    rows.append(np.zeros(n))  # row 0: e = 0 from reset (v6), both kinds
    if kind == "pd":
        for e in PD_ERRORS_M:
            rows += [np.full(n, e), np.full(n, -e)]
        speeds = TRIANGLE_SPEEDS
        for v in speeds:  # last: pd_cost finds them by count
            for a in (TRIANGLE_M, -TRIANGLE_M):
                tri = triangle(v, a, dt=DT)
                rows.append(np.concatenate([tri, np.zeros(n - tri.size)]))
    elif kind == "i":
        for e in I_ERRORS_M:
            rows += [np.full(n, e), np.full(n, -e)]
        k = round(I_PULSE[1] / DT)
        for s in (1.0, -1.0):
            p = np.zeros(n)
            p[:k] = s * I_PULSE[0]
            rows.append(p)
        for e in I_LARGE_ERRORS_M:  # last: i_cost finds them by count
            rows += [np.full(n, e), np.full(n, -e)]
    else:
        raise ValueError(f"no probes for net kind {kind!r}")
    err = np.stack(rows)
    tgt = np.stack([targets(kind, r) for r in rows])
    return Probes(kind, err, tgt, err != 0.0, speeds)


def _blocks(x: np.ndarray) -> np.ndarray:
    """Mean over consecutive 1 s blocks of the last axis: (..., T) -> (..., T / 10)."""
    b = round(BLOCK_S / DT)
    return x.reshape(*x.shape[:-1], x.shape[-1] // b, b).mean(axis=-1)


def _pd_held_blocks(out: np.ndarray, pr: Probes) -> np.ndarray:
    """Sign-fixed 1 s block means of PD outputs on the held-error probes from
    :data:`PD_FROM_S` on: (P, S, blocks), rows in the order (+e1, -e1, +e2, -e2, ...)."""
    held = slice(1, out.shape[1] - 2 * len(pr.speeds))  # row 0: the zero probe; last: triangles
    sign = np.sign(pr.errors[held, :1])  # (S, 1)
    return _blocks(out[:, held] * sign[None])[..., round(PD_FROM_S / BLOCK_S):]


def pd_cost(out: np.ndarray, pr: Probes) -> np.ndarray:
    """Sign, growth and derivative hinges of PD outputs (P, S, T) on ``probes("pd")``: (P,)."""
    blk = _pd_held_blocks(out, pr)
    sign_cost = np.maximum(PD_MARGIN_V - blk, 0.0).mean(axis=(1, 2))
    last = blk[..., -1]  # (P, S): |output| at 30 s, order (+e1, -e1, +e2, -e2, ...)
    pos, neg = last[:, 0::2], last[:, 1::2]  # each rising with |e|
    fall = np.maximum(pos[:, :-1] - pos[:, 1:] - PD_GROW_SLACK_V, 0.0).mean(axis=1) + \
        np.maximum(neg[:, :-1] - neg[:, 1:] - PD_GROW_SLACK_V, 0.0).mean(axis=1)  # fmt: skip
    return sign_cost + fall + _kd_cost(out, pr) + _zero_cost(out)


def _zero_cost(out: np.ndarray) -> np.ndarray:
    """Mean excess of the 1 s block means' |output| over :data:`ZERO_SLACK_V` on the
    zero probe (row 0): (P,)."""
    return np.maximum(np.abs(_blocks(out[:, 0])) - ZERO_SLACK_V, 0.0).mean(axis=-1)


def _kd_cost(out: np.ndarray, pr: Probes) -> np.ndarray:
    """Mean hinge (V of flank difference) of the apparent Kd outside :data:`PD_KD_BAND`."""
    if not pr.speeds:
        return np.zeros(out.shape[0])
    kd = target_gains("pd").kd
    lo, hi = PD_KD_BAND
    n0, cost = out.shape[1] - 2 * len(pr.speeds), 0.0
    for j, v in enumerate(np.repeat(pr.speeds, 2)):
        k = n0 + j
        got = derivative_gain(out[:, k], pr.errors[k], v)  # (P,)
        cost = cost + 2 * v * (np.maximum(lo * kd - got, 0.0) + np.maximum(got - hi * kd, 0.0))
    return cost / (2 * len(pr.speeds))


def i_cost(out: np.ndarray, pr: Probes) -> np.ndarray:
    """Band and rise hinges of integral outputs (P, S, T) on ``probes("i")``: (P,)."""
    n_large = 2 * len(I_LARGE_ERRORS_M)
    first = round(I_FROM_S / BLOCK_S)
    sign = np.sign(pr.errors[:, :1])[None]  # (1, S, 1); pulses have their sign at t = 0
    wrong = np.maximum(I_MARGIN_V - _blocks(out[:, -n_large:] * sign[:, -n_large:]), 0.0)
    large = wrong[..., first:].mean(axis=(1, 2))
    rise = _rise_cost(out, sign, pr.held)  # every held probe, the large ones included
    # band and slope on the held errors and pulses (row 0, the zero probe, has its own term)
    blk_all, tgt_all = _blocks(out[:, 1:-n_large]), _blocks(pr.targets[1:-n_large])[None]
    blk, tgt = blk_all[..., first:], tgt_all[..., first:]
    band = np.maximum(np.abs(blk - tgt) - I_BAND * np.abs(tgt), 0.0).mean(axis=(1, 2))
    at = np.arange(first - 1, tgt_all.shape[-1], round(I_SLOPE_S / BLOCK_S))
    du, dt_ = np.diff(blk_all[..., at], axis=-1), np.diff(tgt_all[..., at], axis=-1)
    slope = np.maximum(np.abs(du - dt_) - I_BAND * np.abs(dt_), 0.0).mean(axis=(1, 2))
    return band + rise + slope + large + _zero_cost(out)


def _rise_cost(out: np.ndarray, sign: np.ndarray, held: np.ndarray) -> np.ndarray:
    """Mean fall of the 10-tick moving mean (sign-fixed) below its running peak beyond
    :data:`I_DROP_SLACK_V`, over the ticks where the error is held: (P,)."""
    k = round(BLOCK_S / DT)
    c = np.cumsum(out * sign, axis=-1)
    mm = (c[..., k - 1:] - np.concatenate([np.zeros_like(c[..., :1]), c[..., :-k]], -1)) / k
    h = held[None, :, k - 1:]
    fall = (np.maximum.accumulate(mm, axis=-1) - mm) * h
    drop = np.maximum(fall - I_DROP_SLACK_V, 0.0)
    worst = np.maximum(fall.max(axis=-1) - I_DRAWDOWN_SLACK_V, 0.0)  # (P, S), v5
    return drop.sum(axis=(1, 2)) / h.sum() + worst.mean(axis=1)


def pd_odd_cost(out: np.ndarray, pr: Probes) -> np.ndarray:
    """Odd-symmetry hinge of PD outputs (P, S, T) on ``probes("pd")``: (P,), V.

    Why: the sign and growth hinges leave each side's gain free, and closed-loop evolution
    used that freedom to make the held map lopsided. Run 58's PD net, evolved on held
    flights to fix a release, gives -4.65 V at e = -1 m against +1.59 V at +1 m and drops
    heavy blimps back on the floor after take-off (docs/training.md). (Run 47's net, weak
    below -1 m, costs only 0.03 V here: the probes end at 1 m; the held flights, not this
    term, make a PD net push down past the integral's clamp.)

    Per held level |e|, on the mean of the 1 s blocks from :data:`PD_FROM_S`: the excess of
    |out(+e) + out(-e)| over :data:`ODD_SLACK_V` + :data:`ODD_FRAC` x the mean of the two
    magnitudes, averaged over the levels. The gain stays the loop's to choose; only the
    difference between the two signs is charged.
    """
    lvl = _pd_held_blocks(out, pr).mean(axis=-1)
    pos, neg = lvl[:, 0::2], lvl[:, 1::2]  # (P, levels), sign-fixed magnitudes
    free = ODD_SLACK_V + ODD_FRAC * 0.5 * (np.abs(pos) + np.abs(neg))
    return np.maximum(np.abs(pos - neg) - free, 0.0).mean(axis=1)


COSTS = {"pd": pd_cost, "i": i_cost}


def identity_cost(kind: str, spec: NetSpec, values: np.ndarray, odd: float = 0.0) -> np.ndarray:
    """Identity cost (V) of each row of parameter values (P, size) of a ``kind`` net;
    ``odd`` > 0 adds that many times :func:`pd_odd_cost` to a PD net's."""
    pr = probes(kind)
    out = simulate(spec, values, pr.errors).output
    cost = COSTS[kind](out, pr)
    if odd > 0 and kind == "pd":
        cost = cost + odd * pd_odd_cost(out, pr)
    return cost
