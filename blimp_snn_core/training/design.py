"""Designed starts for closed-loop evolution, built by hand within the paper's architectures
and bounds: the PD-LIF net (a proportional and a derivative path) and the R-LIF integral
net (a clamped count of the error read out by a staircase), ``blimp-snn design``.

PD net
------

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

Measured beside run 10's evolved integral net (docs/training_runs/evolve_pdi_beh_w1_s0/),
default blimp, 2 seeds, before any evolution: steady state 3.1 cm, overshoot 36 / 32 cm
(PID 39 / 29); the imitation PD net in the same place: 25 cm and 92 / 60 cm with floor
contact.

Derivative levels: the default (0.05-0.45 m, 0.1 m apart) is run 15's start. Beside a
true integrator (the classic one or :func:`designed_i`) it overshoots the 1 m steps by
57-68 cm (PID 39), because it brakes only in the last 0.45 m of a step; the wider set
:data:`WIDE_D_LEVELS_M` brakes from 0.75 m on and keeps a level at 0.05 m for the hover:
41 / 56 cm on the default blimp / servo 1.0 s, 3 seeds (0.1-0.9 m: 39 / 53 cm, but 4.6-6.4
cm steady state: nothing damps the hover). Uneven levels weigh each pulse by the e-range
it stands for (:func:`_widths`).

Integral net
------------
Why (measured, docs/training.md): every evolved integral net was a coarse staircase of
few spikes; those whose 10-tick moving mean never fell back topped out at 1.5-1.9 V after
30 s, short of the ~1.6 V a -10 g blimp needs held, and scaling their decoders up brought
the fall back: range and smoothness came from the same few spikes. :func:`designed_i`
separates them:

* **Counting: rate encoders** (tau_mem = 1, soft reset, bias b = theta / 2). Pair k fires
  at 0.5 +- W e / theta per tick, a sigma-delta modulator: N+ - N- is 2 W / theta x the
  sum of e to within a spike, for |e| <= 1 m. At e = 0 both fire on the same ticks.
  Every pair is the same coder, so every pair counts the same.
* **Integrating: tau_syn = 1.** Hidden 2k reads (+w, -w) from its pair, so its current is
  w (N+ - N-): the integral itself, held exactly while e = 0 (no leak, so no steady-state
  error); 2k + 1 reads (-w, +w), the negative side.
* **Reading out: a staircase.** tau_mem = 0, so v = i - s_prev theta: a neuron is silent
  below its threshold, fires every other tick up to twice it, then every tick; 19
  thresholds step evenly up to the current at the PID's clamp (3.3 V), centred (the
  count rounds to the nearest level: the first step at 0.09 V; uncentred, 0.18 V, and a
  -10 g blimp bounced back onto the floor at take-off), and the decoder weights are the
  least-squares fit of the staircase to Ki x the count up to the clamp (they come out
  nearly equal, 0.157-0.165; within 0.09 V of Ki x the count everywhere). No neuron
  dithers between levels except where the count itself toggles, so the moving mean never
  falls by more than a step.
* **Clamping: two limiters** (the last pair, R-LIF's recurrent weights). They read the
  count like the others with their threshold at the clamp; each spike takes two counts
  off every hidden current (or puts them back, for the negative side), so at the clamp
  the count stops growing, as the PID's clamped integral does, and every neuron keeps
  reading the same count. Why not IWTA-LIF (the paper's integral type): nothing in it
  reaches back from the readout to the count, and without a clamp a blimp held on the
  floor for 30-60 s with a 1 m setpoint overshoots 163-200 cm on release, ceiling
  contact included (``limit=False``, measured beside the designed PD; PID: 112 cm). A
  clamp in the adaptive thresholds instead (th = theta - w N clamped at the floor)
  saturates each level at its own count, so a level that saturated forgets its offset:
  25 cm steady state, tried and dropped.

Conditional integration (``e_sat``, :data:`E_SAT_M`, R-LIF/full): the PID's integral
winds up on every large step, and that, not the P or D term, is what makes its overshoot
(41 cm on the default blimp) and the +1 g blimp's brush with the floor after a 1 m
descent (the lidar is blind below 10 cm, so the P term stops growing there while the
wound integral keeps pushing down). Integrating clip(e, +-0.3 m) instead, a standard
anti-windup, measured on the classic PID itself (5 seeds): 29 cm, no contact, held down
30 s 70 cm against 99. A rate code cannot clip (an encoder driven past one spike a tick
keeps the excess in its membrane and pays it out later, so the count still integrates
the whole error, only late), so this design codes e by levels instead:

* **Encoding: a thermometer code** (as the PD design: tau_mem = 0, no memory). Pair k
  (of 20) fires on every tick while e > c_k (its flipped partner while e < -c_k), on
  every other tick in the 2.5 cm below; c_k = 1.5 cm (k + 1/2) + 1.25 cm centres each
  level's two half-steps on 1.5 cm (k + 1/2), so the pairs' mean spike count is e / 1.5
  cm to within half a level (0.75 cm) for |e| <= 0.29 m (tested), 20 levels from 0.305 m
  on and no further; nothing is kept past the saturation. (The first placement, c_k =
  1.5 cm (k + 1), ``centred=False``, counts the hover's 1-2 cm 1.5x and 5 cm 1.2x; runs
  46-50 were evolved beside it, and the shipped snn_full (run 65, run 47 before it) flies
  it.)
* **Integrating: full connectivity.** Every hidden neuron reads every encoder (+w from
  the positive ones, -w from the negative ones, or the reverse), so each holds the same
  count of the sum; tau_syn = 1 holds it exactly at e = 0, where the first pair's two
  encoders fire together every other tick (the 2.5 cm band spans 0) and cancel exactly.
* The staircase readout and the limiters are the rate-coded design's, the limiters'
  weight scaled to the most a tick can add (20 counts).

Measured (``blimp-snn inspect``): 95 % of Ki e t after 30 s at +-0.2 m by inspect's check
(its target, 1.463 V, is the 1 s window's mean; 94 % of Ki 0.2 30 = 1.485 V, as the
report counts: the staircase's 0.17 V steps), the moving mean never falls, 98 % kept
after a pulse, 0 V at rest; after 30 s, 2.10 V at 0.3 m (the top level sits at 0.305 m)
and 2.17 V beyond 0.305 m (Ki 0.3 30 = 2.23). Beside the classic PD (``pd_snn_i``),
unevolved, ``blimp-snn validate`` 20 of 20 cases: default blimp 2.6 cm steady state,
29 / 15 cm overshoot (PID 2.1, 41 / 27); held down 30 s 68 cm (PID 99). 558 synaptic
operations a tick against the rate code's 83 (``inspect``'s activity): every hidden
neuron reads 40 encoders.

The rate-coded design, measured (``blimp-snn inspect``): 98 % of Ki e t after 30 s at
+-0.2 m (the held map within 0.04 V of Ki e t from 5 cm to 1 m), 98 % kept after a
pulse, largest fall of the moving mean 0.012 V, output(-e) = -output(e) exactly, 0 V at
rest, 3.24 V at the clamp. The limited design before its thresholds were centred flew
beside the classic PD like the PID (default blimp 2.9 cm / 43 cm against 2.2 / 39, 3
seeds) and, held on the floor 30-60 s,
overshot 116-119 cm on release (PID 112; beside the designed PD with
:data:`WIDE_D_LEVELS_M`, 92-95 cm).
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence

import numpy as np

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import REFERENCE_GAINS, PIDGains
from blimp_snn_core.spec import NetSpec

P_LEVELS_M: tuple[float, ...] = (0.025, 0.075, 0.125, 0.175, 0.25, 0.35, 0.45, 0.6, 0.8, 1.0)
"""Proportional levels, m: 5 cm apart near 0 (where the loop hovers), wider beyond."""
D_LEVELS_M: tuple[float, ...] = (0.05, 0.15, 0.25, 0.35, 0.45)
"""Derivative levels, m (each for both signs): run 15's start."""
WIDE_D_LEVELS_M: tuple[float, ...] = (0.05, 0.15, 0.3, 0.5, 0.75)
"""Derivative levels that brake over most of a 1 m step (the start of runs 30 on)."""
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


def _widths(levels: list[float]) -> list[float]:
    """The e-range each level stands for: from the midpoint below it (0 for the first) to
    the midpoint above it (as wide again for the last). Evenly spaced levels get their
    spacing itself, exactly (the rule run 15's start was made with, bit for bit)."""
    steps = np.diff(levels)
    if len(levels) > 1 and np.allclose(steps, steps[0]) and np.isclose(levels[0], steps[0] / 2):
        return [levels[1] - levels[0]] * len(levels)
    out = []
    for j, c in enumerate(levels):
        lo = 0.0 if j == 0 else (levels[j - 1] + c) / 2
        hi = (c + levels[j + 1]) / 2 if j + 1 < len(levels) else 2 * c - lo
        out.append(hi - lo)
    return out


def designed_pd(
    gains: PIDGains = REFERENCE_GAINS, *, p_levels: Sequence[float] = P_LEVELS_M,
    d_levels: Sequence[float] = D_LEVELS_M, d_scale: float = D_SCALE, n: int = 40,
    p_top_m: float | None = None,
) -> ControllerFile:  # fmt: skip
    """The designed PD-LIF/pair net (``n`` + ``n`` neurons) as a controller file.

    ``p_top_m``: the error the last P level stands for up to, m (None: as far above the
    level as the midpoint below it, the rule of every start before run 57). Why: the P
    staircase is Kp x that error beyond the last level, which by the default rule was
    3.0 V for run 47's start (its last level at 0.9 m), short of the integral's clamp
    (3.3 V): a blimp let go after its integral wound to the clamp on the floor climbs on
    until the integral unwinds. The PID's P term matches the clamp at e = 1.11 m; with
    the last level at 1.1 m and ``p_top_m`` 1.5 the net holds Kp x 1.5 = 4.5 V beyond it
    (docs/training.md, runs 57-60). Its decoder weight's bound caps ``p_top_m`` (about
    1.6 m at the reference Kp).
    """
    pairs = n // 2
    p, d = [float(x) for x in p_levels], [float(x) for x in d_levels]
    if len(p) + 2 * len(d) != pairs:
        raise ConfigError("designed PD", "levels", f"need {pairs} encoder pairs: "
                          f"{len(p)} P levels + 2 x {len(d)} D levels")  # fmt: skip
    if sorted(p) != p or sorted(d) != d or min(p + d) <= 0.0 or max(p + d) > 1.1:
        raise ConfigError("designed PD", "levels", "must rise, within (0, 1.1] m")
    if p_top_m is not None:
        # the last level's decoder weight Kp (p_top - lo) (1 - tau_dec) must stay in bounds
        lo_last = 0.0 if len(p) == 1 else (p[-2] + p[-1]) / 2
        w_max = NetSpec.for_net("pd", "lif", "pair", n).block("dec_w").high
        top_max = lo_last + w_max / (gains.kp * (1.0 - DEC_TAU))
        if not (isinstance(p_top_m, numbers.Real) and not isinstance(p_top_m, bool)
                and p[-1] < float(p_top_m) <= top_max):  # NaN and inf fail the range
            raise ConfigError("designed PD", "p_top_m", f"must be a number of metres above the "
                              f"last P level ({p[-1]:g}) and at most {top_max:.3f} (its decoder "
                              f"weight's bound at Kp = {gains.kp:g}), got {p_top_m!r}")  # fmt: skip
    spec = NetSpec.for_net("pd", "lif", "pair", n)
    x = {b.name: np.zeros(b.shape) for b in spec.blocks}
    x["enc_theta"][:] = ENC_THETA
    x["hid_theta"][:] = FAST_THETA
    x["dec_tau_mem"][0] = DEC_TAU
    g = 1.0 - DEC_TAU  # a held spike train of weight w reads w / (1 - tau_dec)
    for k, c in enumerate(p):
        x["enc_w"][k], x["enc_b"][k] = _encoder(c)
        lo = 0.0 if k == 0 else (p[k - 1] + c) / 2
        hi = (c + p[k + 1]) / 2 if k + 1 < len(p) else (
            2 * c - lo if p_top_m is None else float(p_top_m))
        w = gains.kp * (hi - lo) * g
        x["hid_w"][2 * k], x["hid_w"][2 * k + 1] = (2.0, 0.0), (0.0, 2.0)
        x["dec_w"][2 * k], x["dec_w"][2 * k + 1] = w, -w
    for j, c in enumerate(d):
        spacing = _widths(d)[j]  # the e-range whose crossing this level's pulse stands for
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
    if p_top_m is not None:  # (absent: the files made before it, as they were)
        prov["p_top_m"] = float(p_top_m)
    return ControllerFile("pd", spec, values, gains.dt, prov)


# -- the integral net ------------------------------------------------------------------

I_ENC_W, I_ENC_B, I_ENC_THETA = 1.0, 1.0, 2.0
"""Rate encoders (tau_mem = 1, soft reset: sigma-delta modulators): the pair fires at
0.5 +- W e / theta per tick, so the count difference N+ - N- is 2 W / theta x the sum of
e to within one spike, for |e| <= (theta - b) / W = 1 m. At e = 0 both fire on the same
ticks, so nothing reaches the integrator."""
I_HID_W = 0.07
"""Hidden weight per count (tau_syn = 1: the current is I_HID_W (N+ - N-)); with the
thresholds at most 10 (the bound), the clamp's count (133 at the reference Ki) maps to a
current of 9.33."""
I_RIDGE = 1.0
"""Ridge on the decoder weights in the staircase fit. With centred thresholds fitted up to
the clamp the least-squares weights come out nearly equal (0.157-0.165) and the staircase
within 0.09 V of Ki x the count over the whole range, reaching 3.24 V at the clamp; a
ridge of 100 would pull the top down to 2.91 V."""
I_RIDGE_FIRST = 100.0
"""The first design's ridge (uncentred thresholds fitted to 1.3 x the clamp, where 1
left 6 levels unused and doubled the moving mean's largest fall: 0.019 against 0.009 V)."""
I_DEC_TAU = 0.3
"""Decoder leak: the integral net's bound, the most smoothing it allows."""
E_SAT_M = 0.3
"""Conditional integration (``design --net i --e-sat``): the level-coded integral net
integrates Ki x clip(e, +-0.3 m); why and what it was measured to do: the module's
docstring. 0.3 m keeps e = 0.2 m, where the open-loop check holds the level, inside the
linear range."""


def _staircase(i: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Spike rate of tau_mem = 0 neurons with soft reset under a held current ``i``:
    v = i - s_prev theta, so 0 up to theta, every other tick up to 2 theta, then every tick."""
    i, theta = i[:, None], theta[None, :]
    return 0.5 * (i > theta) + 0.5 * (i > 2 * theta)


I_LIMIT_W = 2.0
"""Recurrent weight of a limiter spike, x the hidden weight x the most counts a tick can
add (1 for the rate code at |e| >= 1 m, 20 for the level code at |e| >= e_sat): a
limiter firing every other tick takes back as much as a tick can add, so the count stops
at the clamp."""


def designed_i(gains: PIDGains = REFERENCE_GAINS, *, n: int = 40, ridge: float | None = None,
               limit: bool = True, e_sat: float | None = None,
               centred: bool = True) -> ControllerFile:  # fmt: skip
    """The designed integral net: a count of e held in synaptic currents, read out by a
    staircase fitted to Ki x the count, clamped at the PID's clamp by two limiter neurons
    (R-LIF/pair); ``limit=False``: without them (IWTA-LIF/pair, the first design, runs
    30-33: it winds up). ``e_sat`` (m): count a level code of e instead, which saturates
    there, so the net integrates Ki x clip(e, +-e_sat): conditional integration
    (R-LIF/full, :data:`E_SAT_M`); ``centred=False``: its first level placement (runs
    46-50; the shipped snn_full's net). See the module's docstring."""
    if e_sat is not None and not (isinstance(e_sat, numbers.Real) and not isinstance(
            e_sat, bool) and 0.05 <= float(e_sat) <= 0.5):  # NaN and inf fail the range
        raise ConfigError("designed integral", "e_sat", f"must be a number of metres in "
                          f"[0.05, 0.5], got {e_sat!r}")  # fmt: skip
    if e_sat is not None and not limit:
        raise ConfigError("designed integral", "e_sat", "needs the limiters (limit=True)")
    if e_sat is None and not centred:
        raise ConfigError("designed integral", "centred", "the level placement needs e_sat")
    pairs = n // 2 if not limit else n // 2 - 1  # readout pairs; the last pair limits
    conn = "pair" if e_sat is None else "full"
    spec = NetSpec.for_net("i", "rlif" if limit else "iwta", conn, n)
    x = {b.name: np.zeros(b.shape) for b in spec.blocks}
    if e_sat is None:
        x["enc_w"][:], x["enc_b"][:] = I_ENC_W, I_ENC_B
        x["enc_tau_mem"][:], x["enc_theta"][:] = 1.0, I_ENC_THETA
        volts_per_count = gains.ki * gains.dt * I_ENC_THETA / (2.0 * I_ENC_W)
        w_hid, most_per_tick = I_HID_W, 1  # one count a tick at most (|e| <= 1 m)
    else:
        # Level k (of n/2) fires on every tick while e > c_k, on every other tick in the
        # theta / W = 2.5 cm below (tau_mem = 0: no memory, so nothing is kept past the
        # saturation). c_k = spacing (k + 1/2) + theta / (2 W) centres each level's two
        # half-steps on spacing (k + 1/2), so the pairs' mean spike count is e / spacing to
        # within half a level (0.75 cm at e_sat 0.3; at e_sat 0.05 the 2.5 cm bands span
        # several levels, still within 0.5 cm), up to e_sat + theta / (4 W) (levels at
        # spacing (k + 1) overcounted the hover's 1-2 cm by 1.5x).
        spacing = e_sat / (n // 2)
        for k in range(n // 2):
            c = spacing * (k + 0.5) + ENC_THETA / 4.0 if centred else spacing * (k + 1)
            x["enc_w"][k], x["enc_b"][k] = _encoder(c)
        if not np.all(x["enc_w"] == 2.0):  # theta / (2 W) above assumes W = 2 (c <= 0.5 m)
            raise ConfigError("designed integral", "e_sat", f"{e_sat!r} m with n = {n} puts "
                              "the top level above 0.5 m")  # fmt: skip
        x["enc_theta"][:] = ENC_THETA
        volts_per_count = gains.ki * gains.dt * spacing
        w_hid, most_per_tick = I_HID_W * spacing, n // 2
    i_max = w_hid * gains.i_clamp / volts_per_count  # current at the clamp
    if limit:
        # First steps evenly, centred (the count rounds to the nearest level), fitted over
        # what the count can reach: up to the clamp.
        theta = i_max * (np.arange(1, pairs + 1) - 0.5) / pairs
        grid = np.linspace(0.0, i_max, 800)
    else:  # the first design (runs 30-33), as it was
        theta = i_max * np.arange(1, pairs + 1) / pairs
        grid = np.linspace(0.0, 1.3 * i_max, 800)
    if ridge is None:
        ridge = I_RIDGE if limit else I_RIDGE_FIRST
    rates = _staircase(grid, theta)
    target = np.minimum(grid / w_hid * volts_per_count, gains.i_clamp) * (1.0 - I_DEC_TAU)
    d = np.linalg.solve(rates.T @ rates + ridge * np.eye(pairs), rates.T @ target)
    if e_sat is None:  # hidden 2k reads its own pair
        for k in range(n // 2):
            x["hid_w"][2 * k], x["hid_w"][2 * k + 1] = (w_hid, -w_hid), (-w_hid, w_hid)
    else:  # every hidden neuron reads every pair: the sum over the levels
        x["hid_w"][0::2, 0::2], x["hid_w"][0::2, 1::2] = w_hid, -w_hid
        x["hid_w"][1::2] = -x["hid_w"][0::2]
    for k in range(pairs):
        x["hid_theta"][2 * k : 2 * k + 2] = theta[k]
        x["dec_w"][2 * k], x["dec_w"][2 * k + 1] = d[k], -d[k]
    x["hid_tau_syn"][:] = 1.0
    if limit:
        # Hidden 2k reads +count, 2k + 1 -count. The limiters (the last pair) fire above
        # the count at the clamp; each spike takes I_LIMIT_W x the most a tick can add off
        # (or back onto) every current alike, so every neuron keeps reading the same,
        # clamped, count.
        lp, ln = n - 2, n - 1
        x["hid_theta"][lp], x["hid_theta"][ln] = i_max, i_max
        r = I_LIMIT_W * most_per_tick * w_hid
        x["hid_w_rec"][0::2, lp], x["hid_w_rec"][1::2, lp] = -r, r
        x["hid_w_rec"][0::2, ln], x["hid_w_rec"][1::2, ln] = r, -r
    x["dec_tau_mem"][0] = I_DEC_TAU
    values = spec.flatten(x)
    if np.any(values < spec.low) or np.any(values > spec.high) or np.any(d <= 0.0):
        raise ConfigError("designed integral", "gains", "a parameter leaves the spec's "
                          "bounds (Ki or the clamp too large for the levels)")  # fmt: skip
    prov = {"source": "designed (blimp_snn_core.training.design)", "ridge": ridge,
            "limit": limit,
            **({} if e_sat is None else {"e_sat_m": e_sat, "centred": centred}),
            "gains_v": {"ki": gains.ki, "i_clamp": gains.i_clamp}}
    return ControllerFile("i", spec, values, gains.dt, prov)

