"""A designed start for the PD-LIF net: a proportional and a derivative path, built by hand.

Why (measured, docs/training.md "Why the PD nets had no derivative"): no PD net that
imitation or closed-loop evolution made had derivative action. On error triangles (0.6 m
at 0.05-0.2 m/s, :func:`blimp_snn_core.behaviour.derivative_gain`) their apparent Kd was
-2.5 to +0.3 V s/m against the target's 4.62, for all three 50,000-generation imitation
seeds, the evolved pairs and 6,000 more generations of imitation on smooth (sine) errors
that reward a derivative. Beside the evolved integral net, the classic PD with Kd = 0
overshoots the 1 m steps by 58-76 cm; with 0.5 Kd by 35-37 cm, with Kd by 16-18 cm. So
the loop needs the D term, and CMA-ES with a small step from a net without one does not
find the structure that makes it: a derivative needs two hidden neurons that read the same
encoder through different time constants, with decoder weights of opposite sign.

This module builds that structure within the paper's LIF/pair architecture and bounds
(40 + 40 neurons, no new parameter), as the start of closed-loop evolution (the role the
imitation net plays in ``blimp-snn evolve``); evolution then tunes every parameter.

* **Encoding: a thermometer code.** Encoders have no membrane memory (tau_mem = 0), so
  ``v = W e + b - s_prev theta``: the positive neuron of pair k fires on every tick while
  e > c_k (its level), its flipped partner while e < -c_k, and in a 2.5 cm band (the
  input between theta and 2 theta) on every other tick, a dither between levels. No
  state, so no wind-up and no float-underflow dependence.
* **Proportional pairs** (levels ``p_levels``): hidden 2k copies the positive encoder,
  2k+1 the negative one (tau = 0); decoder weights +d_k and -d_k with d_k = Kp x (the
  e-range the level stands for) x (1 - tau_dec): the held map is a staircase on Kp e.
* **Derivative pairs** (levels ``d_levels``, each used twice: once for e > 0 from the
  positive encoder, once for e < 0 from the negative one): hidden 2k is a fast copy of
  the encoder, 2k+1 a delayed copy (synaptic decay ``slow_tau``, threshold
  ``slow_theta``: it turns on ~0.7 s after the encoder and off ~1.3 s after it). Decoder
  +d, -d: zero while the error is held, a pulse of one sign each time |e| crosses the
  level outwards and of the other when it crosses back, so with levels spaced 0.1 m
  apart the pulses average to ~Kd de/dt for speeds of 0.05-0.2 m/s; ``d_scale`` sets
  the gain (1.7: apparent Kd 3.2-4.5 V s/m on the triangles, against 4.62).

Measured beside the evolved integral net (``pd_snn_i_iwta.json``), default blimp, 2 seeds,
before any evolution: steady state 3.1 cm, overshoot 36 / 32 cm (PID 39 / 29); the
imitation PD net in the same place: 25 cm and 92 / 60 cm with floor contact.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import REFERENCE_GAINS, PIDGains
from blimp_snn_core.spec import NetSpec

P_LEVELS_M: tuple[float, ...] = (0.025, 0.075, 0.125, 0.175, 0.25, 0.35, 0.45, 0.6, 0.8, 1.0)
"""Proportional levels, m: 5 cm apart near 0 (where the loop hovers), wider beyond."""
D_LEVELS_M: tuple[float, ...] = (0.05, 0.15, 0.25, 0.35, 0.45)
"""Derivative levels, m (each for both signs): the braking range of a 1 m step."""
D_SCALE = 1.7
"""Derivative gain as a multiple of Kd x spacing per pulse-second (see the docstring)."""
ENC_THETA = 0.05
"""Encoder threshold (the floor): the 2.5 cm dither band is theta / |W| wide."""
FAST_THETA = 0.5
SLOW_TAU_SYN = 0.9
SLOW_THETA = 2.5
"""Delayed copy: input 10 x its weight at steady state, firing on every tick above 2
theta (after ~0.7 s), stopping below theta (~1.3 s after the encoder stops)."""
DEC_TAU = 0.5
"""Decoder leak: smooths the staircase and the pulses over ~0.15 s."""


def _encoder(level: float) -> tuple[float, float]:
    """(W, b) of an encoder pair that fires on every tick while |e| > level (W e > 2 theta - b)."""
    w = 2.0 if level <= 0.5 else 1.0  # b in [-1, 1] reaches levels up to 0.55 / 1.1 m
    return w, 2.0 * ENC_THETA - w * level


def designed_pd(
    gains: PIDGains = REFERENCE_GAINS, *, p_levels: Sequence[float] = P_LEVELS_M,
    d_levels: Sequence[float] = D_LEVELS_M, d_scale: float = D_SCALE, n: int = 40,
) -> ControllerFile:  # fmt: skip
    """The designed PD-LIF/pair net (``n`` + ``n`` neurons) as a controller file."""
    pairs = n // 2
    p, d = [float(x) for x in p_levels], [float(x) for x in d_levels]
    if len(p) + 2 * len(d) != pairs:
        raise ConfigError("designed PD", "levels", f"need {pairs} encoder pairs: "
                          f"{len(p)} P levels + 2 x {len(d)} D levels")  # fmt: skip
    if sorted(p) != p or sorted(d) != d or min(p + d) <= 0.0 or max(p + d) > 1.1:
        raise ConfigError("designed PD", "levels", "must rise, within (0, 1.1] m")
    spec = NetSpec.for_net("pd", "lif", "pair", n)
    x = {b.name: np.zeros(b.shape) for b in spec.blocks}
    x["enc_theta"][:] = ENC_THETA
    x["hid_theta"][:] = FAST_THETA
    x["dec_tau_mem"][0] = DEC_TAU
    g = 1.0 - DEC_TAU  # a held spike train of weight w reads w / (1 - tau_dec)
    for k, c in enumerate(p):
        x["enc_w"][k], x["enc_b"][k] = _encoder(c)
        lo = 0.0 if k == 0 else (p[k - 1] + c) / 2
        hi = (c + p[k + 1]) / 2 if k + 1 < len(p) else 2 * c - lo
        w = gains.kp * (hi - lo) * g
        x["hid_w"][2 * k], x["hid_w"][2 * k + 1] = (2.0, 0.0), (0.0, 2.0)
        x["dec_w"][2 * k], x["dec_w"][2 * k + 1] = w, -w
    spacing = d[1] - d[0] if len(d) > 1 else d[0]
    for j, c in enumerate(d):
        for side, sign in ((0, 1.0), (1, -1.0)):
            k = len(p) + 2 * j + side
            x["enc_w"][k], x["enc_b"][k] = _encoder(c)
            reads = (2.0, 0.0) if side == 0 else (0.0, 2.0)
            x["hid_w"][2 * k] = reads  # fast copy of the encoder of this side
            x["hid_w"][2 * k + 1] = tuple(r / 2.0 for r in reads)  # delayed copy
            x["hid_tau_syn"][2 * k + 1] = SLOW_TAU_SYN
            x["hid_theta"][2 * k + 1] = SLOW_THETA
            w = sign * d_scale * gains.kd * spacing * g
            x["dec_w"][2 * k], x["dec_w"][2 * k + 1] = w, -w
    values = spec.flatten(x)
    if np.any(values < spec.low) or np.any(values > spec.high):
        raise ConfigError("designed PD", "gains", "a parameter leaves the spec's bounds "
                          "(lower d_scale or the gains)")  # fmt: skip
    prov = {"source": "designed (blimp_snn_core.training.design)", "d_scale": d_scale,
            "p_levels_m": p, "d_levels_m": d, "gains_v": {"kp": gains.kp, "kd": gains.kd}}
    return ControllerFile("pd", spec, values, gains.dt, prov)
