"""Batched closed-loop flights: P controllers x K blimps, numba-compiled, parallel over jobs.

This is :func:`blimp_snn_core.closed_loop.run_closed_loop` for a whole population at
once, for closed-loop evolution. Per control tick k of every job (individual p flying
blimp k)::

    e_k = ref_k - y_k,   u_k = controller(e_k),   y_{k+1} = blimp(u_k)

with the controller of a :mod:`blimp_snn_core.controllers` mode (``snn_pd``,
``pd_snn_i``, ``snn_full``, and the classic ``pid`` / ``pd`` as baselines) and the blimp
of :mod:`blimp_snn_core.plants.blimp` (sequencer, rotor, semi-implicit Euler substeps,
floor and ceiling, air current, lidar). Every (individual, blimp) job runs in one
``numba.prange`` iteration with its state in thread-local arrays; the SNN step is
event-driven like :mod:`~blimp_snn_core.population.numba_backend` (only the weight
columns of neurons that spiked are added) and applies the spec's threshold floor.

Why the noise is drawn in numpy and passed in: the kernel then reproduces
``run_closed_loop(controller, Blimp(params, seed=s), schedule)`` tick for tick, because
:func:`prepare_flights` pops the same numbers from the same
:class:`numpy.random.SeedSequence` streams as ``Blimp`` and ``Lidar`` do (a fresh
``Blimp`` resets once when built and once more when the loop starts). In float64 the
SNN modes agree to ~1e-14 (BLAS orders its dense sums differently); the PID and PD
modes with ``fast_thrust=False`` are bit-identical.

Usage::

    flights = prepare_flights([params_a, params_b], seeds=[0, 1], references=schedule)
    res = fly("snn_full", flights, pd=(pd_spec, pd_values), i=(i_spec, i_values))
    res.altitude                # (P, K, T) true altitude, m
    res.feature("abs_err")      # (P, K) sum over ticks of |ref - h|, m
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from blimp_snn_core.metrics import CONTACT_TOL_M, TAKEOFF_CLEARANCE_M
from blimp_snn_core.pid import REFERENCE_GAINS, PIDGains
from blimp_snn_core.plants.blimp import AIR_NOISE_BLOCK as _AIR_BLOCK
from blimp_snn_core.plants.lidar import NOISE_BLOCK as _LIDAR_BLOCK
from blimp_snn_core.plants.params import BlimpParams
from blimp_snn_core.schedule import Schedule
from blimp_snn_core.spec import NetSpec, dense, pair_blocks

try:
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None


MODES: tuple[str, ...] = ("pid", "pd", "snn_pd", "pd_snn_i", "snn_full")

FEATURES: tuple[str, ...] = (
    "abs_err",
    "sq_err",
    "tail_abs_err",
    "tail_ticks",
    "overshoot",
    "max_overshoot",
    "effort",
    "chatter",
    "floor_ticks",
    "ceiling_ticks",
    "reversals",
)
"""Per-job fitness ingredients (sums over ticks, so they add across runs), on the true
altitude h_k at tick k:

* ``abs_err``, ``sq_err``: sum |ref_k - h_k|, sum (ref_k - h_k)^2;
* ``tail_abs_err``, ``tail_ticks``: the same sum over the last ``tail_s`` of every hold
  (the steady-state window) and the number of ticks in it;
* ``overshoot``, ``max_overshoot``: per setpoint change, the largest excursion past the
  new setpoint in the step's direction (>= 0); their sum and maximum, m;
* ``effort``: sum |u_k| (V); ``chatter``: sum |u_k - u_{k-1}| (V);
* ``floor_ticks``, ``ceiling_ticks``: ticks with h_k at the floor / at the ceiling after
  take-off (the first tick more than ``metrics.TAKEOFF_CLEARANCE_M`` above the floor; a
  flight that never takes off counts every tick), as :func:`blimp_snn_core.metrics.contact`;
* ``reversals``: servo direction changes commanded (each costs a turn without thrust).
"""
_NF = len(FEATURES)


PLANT_FIELDS: tuple[str, ...] = (
    "inv_mass", "drag_linear", "drag_quadratic", "air_a", "air_gain", "air_sigma",
    "floor", "ceiling", "substep", "deadzone", "u_max", "servo_move", "motor_lag",
    "thrust_max", "thrust_exponent", "resolution", "min_range", "max_range", "h0",
    "takeoff", "floor_contact", "ceiling_contact",
)  # fmt: skip
"""Columns of :attr:`Flights.plant`: per-flight constants as ``Blimp`` derives them, and
the altitudes of the contact count as :func:`blimp_snn_core.metrics.contact` has them
(take-off: floor + TAKEOFF_CLEARANCE_M; contact: within CONTACT_TOL_M of a limit). Why
columns and not the constants: a module-level constant is frozen into the numba cache,
which only ``flight.py``'s own edits invalidate (a clearance changed in metrics.py once
left the cached kernel on the old value while ``validate`` used the new one)."""
_PF = {name: j for j, name in enumerate(PLANT_FIELDS)}
# The kernel reads the columns by position (numba does not bounds-check): pin the tail.
assert PLANT_FIELDS[18:] == ("h0", "takeoff", "floor_contact", "ceiling_contact")


def _jit(**kw):
    """numba.njit when numba is present; functions stay plain Python otherwise."""
    if numba is None:
        return lambda f: f
    return numba.njit(cache=True, nogil=True, **kw)


# ---------------------------------------------------------------------------------------
# Kernel


@_jit(parallel=True)
def _kernel(
    pid_c, pid_on, pid_i,
    lay, enc_w, enc_b, enc_tau, enc_theta, pair_w, ff_t,
    hid_tau_syn, hid_tau, hid_theta, w_rec_t, tau_th, w_th_t, th_floor, dec_w, dec_tau,
    assign, ref, tail, plant, plant_i, buoy, air_noise, lid_noise,
    fast_thrust, record, rec_h, rec_y, rec_u, feats,
):  # fmt: skip
    """Every job (p, kk) flies flight row ``assign[p, kk]``; see :func:`fly` for shapes.

    The SNN arrays have a leading net axis n (0: PD net, 1: integral net); ``lay[n]`` is
    (n_enc, n_hid, is_pair, has_rec, has_th, on, pair wiring...). The SNN step keeps the
    operation order of :class:`blimp_snn_core.snn.SNN` term for term: the recurrent and
    the feed-forward inputs are each summed before they are added to the decayed current
    (a pair-connectivity sum has two terms, so it is bit-exact), and the adaptive
    threshold is clamped at the floor before the spike comparison; only the order inside
    the dense sums (W^r, W^th, full W^h, the decoder) differs from BLAS's. Spikes are
    0.0 / 1.0 floats and the weight columns of the spiking neurons are gathered into an
    index list first, so no loop branches on a spike (random spike patterns mispredict).
    The step is written out here rather than called: a function taking some thirty
    arrays per tick costs more in reference counting than the step itself.
    """
    n_pop, n_k = assign.shape
    n_t = ref.shape[1]
    n_e_max, n_h_max = enc_w.shape[2], hid_theta.shape[2]
    for job in numba.prange(n_pop * n_k):
        p = job // n_k
        kk = job - p * n_k
        r = assign[p, kk]
        # Controller constants of individual p (PID part and the sum's saturation).
        kp, kd, ki_dt, i_clamp = pid_c[p, 0], pid_c[p, 1], pid_c[p, 2], pid_c[p, 3]
        pid_umax, d_div, window, u_max = pid_c[p, 4], pid_c[p, 5], pid_c[p, 6], pid_c[p, 7]
        # Plant constants of flight r (PLANT_FIELDS order).
        pf = plant[r]
        inv_m, c1, c2, air_a, air_gain, air_sigma = pf[0], pf[1], pf[2], pf[3], pf[4], pf[5]
        floor, ceiling, hs, dz, umax_a, move = pf[6], pf[7], pf[8], pf[9], pf[10], pf[11]
        lag, tmax, texp, res, rmin, rmax = pf[12], pf[13], pf[14], pf[15], pf[16], pf[17]
        n_sub, delay = plant_i[r, 0], plant_i[r, 1]
        sqrt_law = fast_thrust and texp == 1.5
        # SNN state: zeros, thresholds at their base.
        v_e, s_e = np.zeros((2, n_e_max)), np.zeros((2, n_e_max))
        i_h, v_h, s_h = np.zeros((2, n_h_max)), np.zeros((2, n_h_max)), np.zeros((2, n_h_max))
        th = np.zeros((2, n_h_max))
        for n in range(2):
            if lay[n, 5]:
                for i in range(lay[n, 1]):
                    th[n, i] = hid_theta[n, p, i]
        y_net, acc = np.zeros(2), np.zeros(n_h_max)
        idx = np.zeros(max(n_e_max, n_h_max), np.int64)
        # Blimp.reset(h0): at rest, servo up, motors off, air force from its stationary law,
        # first reading fills the delay pipe.
        h, vel, takeoff, floor_c, ceil_c = pf[18], 0.0, pf[19], pf[20], pf[21]
        tdir, ang, mv = 1, 0.0, 0.0
        air = air_sigma * air_noise[r, 0]
        x = h + lid_noise[r, 0]
        if res > 0:
            x = res * np.rint(x / res)
        x = min(max(x, rmin), rmax)
        pipe = np.full(delay + 1, x)
        pos = 0
        y = x
        e1, e2, integ = 0.0, 0.0, 0.0
        f_abs, f_sq, f_tail, f_tail_n, f_os, f_os_max = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        f_eff, f_chat, f_floor, f_ceil, f_rev = 0.0, 0.0, 0.0, 0.0, 0.0
        seg_dir, seg_max, u_prev = 0.0, 0.0, 0.0
        airborne = False
        for k in range(n_t):
            rk = ref[r, k]
            e = rk - y
            # Controller: SumController adds its parts to 0.0, then saturates.
            total = 0.0
            if pid_on:
                if k == 0:
                    e1, e2 = e, e  # PID: e_{-1} = e_{-2} = e_0
                pid = kp * e
                if pid_i:
                    integ = min(max(integ + ki_dt * e, -i_clamp), i_clamp)
                    pid += integ
                back = e1 if window == 1.0 else e2
                pid += kd * (e - back) / d_div
                e2, e1 = e1, e
                total += min(max(pid, -pid_umax), pid_umax)
            for n in range(2):  # the PD net, then the integral net
                if lay[n, 5] == 0:
                    continue
                ne, nh = lay[n, 0], lay[n, 1]
                # Encoding layer (tau_syn = 0): v = (tau v - s theta) + (w e + b).
                for j in range(ne):
                    v = (enc_tau[n, p, j] * v_e[n, j] - s_e[n, j] * enc_theta[n, p, j]) + (
                        enc_w[n, p, j] * e + enc_b[n, p, j]
                    )
                    v_e[n, j] = v
                    s_e[n, j] = np.float64(v > enc_theta[n, p, j])
                # Hidden current: decay, + W^r s_hid(t-1), + W^h s_enc(t), each summed first.
                for i in range(nh):
                    i_h[n, i] *= hid_tau_syn[n, p, i]
                if lay[n, 3]:
                    m = 0
                    for j in range(nh):  # active list, branch-free
                        idx[m] = j
                        m += np.int64(s_h[n, j] > 0.0)
                    for i in range(nh):
                        acc[i] = 0.0
                    for q in range(m):
                        j = idx[q]
                        for i in range(nh):
                            acc[i] += w_rec_t[n, p, j, i]
                    for i in range(nh):
                        i_h[n, i] += acc[i]
                m = 0
                for j in range(ne):
                    idx[m] = j
                    m += np.int64(s_e[n, j] > 0.0)
                if lay[n, 2]:  # pair: two terms per hidden neuron, gathered
                    for i in range(nh):
                        a = pair_w[n, p, i, 0] * s_e[n, lay[n, 6 + 2 * i]]
                        b = pair_w[n, p, i, 1] * s_e[n, lay[n, 7 + 2 * i]]
                        i_h[n, i] += a + b
                else:
                    for i in range(nh):
                        acc[i] = 0.0
                    for q in range(m):
                        j = idx[q]
                        for i in range(nh):
                            acc[i] += ff_t[n, p, j, i]
                    for i in range(nh):
                        i_h[n, i] += acc[i]
                # Membrane, soft reset by the threshold crossed at t-1: (tau v - s th) + i.
                for i in range(nh):
                    v_h[n, i] = (hid_tau[n, p, i] * v_h[n, i] - s_h[n, i] * th[n, i]) + i_h[n, i]
                if lay[n, 4]:
                    # IWTA: th = max(floor, (th - theta) tau_th + theta + W^th s_enc(t)).
                    for i in range(nh):
                        acc[i] = 0.0
                    for q in range(m):
                        j = idx[q]
                        for i in range(nh):
                            acc[i] += w_th_t[n, p, j, i]
                    fl = th_floor[n, p]
                    for i in range(nh):
                        base = hid_theta[n, p, i]
                        t = (th[n, i] - base) * tau_th[n, p, i] + base + acc[i]
                        th[n, i] = fl if t < fl else t
                for i in range(nh):
                    s_h[n, i] = np.float64(v_h[n, i] > th[n, i])
                # Decoder y = tau y + W^d . s, in four partial sums (latency, not order).
                a0, a1, a2, a3 = 0.0, 0.0, 0.0, 0.0
                n4 = nh - nh % 4
                for i in range(0, n4, 4):
                    a0 += dec_w[n, p, i] * s_h[n, i]
                    a1 += dec_w[n, p, i + 1] * s_h[n, i + 1]
                    a2 += dec_w[n, p, i + 2] * s_h[n, i + 2]
                    a3 += dec_w[n, p, i + 3] * s_h[n, i + 3]
                for i in range(n4, nh):
                    a0 += dec_w[n, p, i] * s_h[n, i]
                yn = dec_tau[n, p] * y_net[n] + ((a0 + a1) + (a2 + a3))
                y_net[n] = yn
                total += yn
            u = min(max(total, -u_max), u_max)
            # Features of tick k: the state when the command is issued.
            err = rk - h
            f_abs += abs(err)
            f_sq += err * err
            if tail[r, k]:
                f_tail += abs(err)
                f_tail_n += 1.0
            if k > 0 and rk != ref[r, k - 1]:
                f_os += seg_max
                f_os_max = max(f_os_max, seg_max)
                seg_dir = 1.0 if rk > ref[r, k - 1] else -1.0
                seg_max = 0.0
            seg_max = max(seg_max, seg_dir * (h - rk))
            f_eff += abs(u)
            if k > 0:
                f_chat += abs(u - u_prev)
            u_prev = u
            if h > takeoff:  # take-off, as metrics.contact
                airborne = True
            if airborne:  # on the floor before take-off is not contact
                if h <= floor_c:
                    f_floor += 1.0
                elif h >= ceil_c:
                    f_ceil += 1.0
            if record:
                rec_h[p, kk, k] = h
                rec_y[p, kk, k] = y
                rec_u[p, kk, k] = u
            # Blimp.step(u): per substep the sequencer, the rotor, then semi-implicit Euler.
            f_const = buoy[r, k] + air
            for _ in range(n_sub):
                uc = min(max(u, -umax_a), umax_a)
                mag = abs(uc)
                if mag >= dz:
                    nd = 1 if uc > 0 else -1
                    if nd != tdir:
                        f_rev += 1.0
                    tdir = nd
                else:
                    mag = 0.0
                goal = 0.0 if tdir > 0 else 180.0
                if ang != goal:
                    if abs(goal - ang) <= move:
                        ang = goal
                    else:
                        ang = ang + math.copysign(move, goal - ang)
                va = mag if ang == goal else 0.0
                mv += (va - mv) * lag
                if mv <= 0.0 or (ang != 0.0 and ang != 180.0):
                    thrust = 0.0
                else:
                    direction = 1.0 if ang == 0.0 else -1.0
                    ratio = mv / umax_a
                    if sqrt_law:  # r**1.5 within 1 ulp, ten times faster than pow
                        thrust = direction * tmax * (ratio * math.sqrt(ratio))
                    else:
                        thrust = direction * tmax * ratio**texp
                force = thrust + f_const - c1 * vel - c2 * vel * abs(vel)
                vel += force * inv_m * hs
                h += vel * hs
                if h <= floor:
                    h = floor
                    vel = max(vel, 0.0)
                elif h >= ceiling:
                    h = ceiling
                    vel = min(vel, 0.0)
            air = air_a * air + air_gain * air_noise[r, k + 1]
            # Lidar.measure(h): noise, quantisation, range clip, then the delay pipe.
            x = h + lid_noise[r, k + 1]
            if res > 0:
                x = res * np.rint(x / res)
            x = min(max(x, rmin), rmax)
            pipe[pos] = x
            pos = pos + 1 if pos < delay else 0
            y = pipe[pos]
        f_os += seg_max
        f_os_max = max(f_os_max, seg_max)
        fo = feats[p, kk]
        fo[0], fo[1], fo[2], fo[3], fo[4], fo[5] = f_abs, f_sq, f_tail, f_tail_n, f_os, f_os_max
        if not airborne:  # never took off: every tick on the floor (as metrics.contact)
            f_floor = float(n_t)
        fo[6], fo[7], fo[8], fo[9], fo[10] = f_eff, f_chat, f_floor, f_ceil, f_rev


# ---------------------------------------------------------------------------------------
# Flights: plant constants, schedules and pre-drawn noise


@dataclass(frozen=True)
class Flights:
    """R prepared blimp flights of T ticks: everything the kernel reads per flight row."""

    reference: np.ndarray
    """Setpoint per tick, (R, T), m."""
    tail: np.ndarray
    """Steady-state window mask, (R, T) bool: the last ``tail_s`` of every hold."""
    plant: np.ndarray
    """Float constants, (R, len(PLANT_FIELDS))."""
    plant_int: np.ndarray
    """Integer constants (substeps per tick, lidar delay samples), (R, 2)."""
    force_n: np.ndarray
    """Net buoyancy plus disturbance force per tick, (R, T), N (positive up)."""
    air_noise: np.ndarray
    """Standard normals of the air current, (R, T + 1), in the order Blimp pops them."""
    lidar_noise: np.ndarray
    """Lidar noise (already times sigma), (R, T + 1), m, in the order Lidar pops it."""
    dt: float = 0.1

    @property
    def rows(self) -> int:
        return int(self.reference.shape[0])

    @property
    def ticks(self) -> int:
        return int(self.reference.shape[1])


def noise_streams(
    seed: int | Sequence[int], ticks: int, lidar_sigma_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The air-current normals and lidar noise one ``run_closed_loop`` over ``ticks`` uses.

    Mirrors ``Blimp(params, seed=seed)``: ``SeedSequence(seed).spawn(2)`` gives the lidar's
    and the air current's streams; both pop their blocks from the end. Building the blimp
    resets it once (one air block drawn and then discarded by the loop's own reset, one
    lidar sample used), the loop's reset takes one more of each, and each tick one more.
    Returns two arrays of ``ticks + 1`` values.
    """
    lidar_ss, air_ss = np.random.SeedSequence(seed).spawn(2)
    air_rng = np.random.default_rng(air_ss)
    air_rng.standard_normal(_AIR_BLOCK)  # the block of the reset inside Blimp.__init__
    n_air = -(-(ticks + 1) // _AIR_BLOCK)
    air = np.concatenate([air_rng.standard_normal(_AIR_BLOCK)[::-1] for _ in range(n_air)])
    lid_rng = np.random.default_rng(lidar_ss)
    n_lid = -(-(ticks + 2) // _LIDAR_BLOCK)
    lid = np.concatenate(
        [(lid_rng.standard_normal(_LIDAR_BLOCK) * lidar_sigma_m)[::-1] for _ in range(n_lid)]
    )
    return air[: ticks + 1].copy(), lid[1 : ticks + 2].copy()


def _plant_row(params: BlimpParams, dt: float, h0: float) -> tuple[list[float], list[int]]:
    """The constants ``Blimp`` derives from its parameters, computed the way it does."""
    a, d, li = params.actuator, params.dynamics, params.lidar
    air_a = math.exp(-dt / d.air_current_tau_s)
    n_sub = max(1, round(dt / d.substep_s))
    hs = dt / n_sub
    deg_per_s = math.inf if a.servo_reversal_time_s == 0 else 180.0 / a.servo_reversal_time_s
    tau = a.motor_time_constant_s
    ceiling = d.ceiling_m if d.ceiling_m is not None else math.inf
    h = max(float(h0), d.floor_m)
    h = min(h, d.ceiling_m) if d.ceiling_m is not None else h
    row = {
        "inv_mass": 1.0 / d.effective_mass_kg,
        "drag_linear": d.drag_linear_n_per_mps,
        "drag_quadratic": d.drag_quadratic_n_per_mps2,
        "air_a": air_a,
        "air_gain": d.air_current_sigma_n * math.sqrt(1.0 - air_a**2),
        "air_sigma": d.air_current_sigma_n,
        "floor": d.floor_m,
        "ceiling": ceiling,
        "substep": hs,
        "deadzone": a.deadzone_v,
        "u_max": a.u_max_v,
        "servo_move": deg_per_s * hs,
        "motor_lag": 1.0 if tau == 0 else 1.0 - math.exp(-hs / tau),
        "thrust_max": a.thrust_max_n,
        "thrust_exponent": a.thrust_exponent,
        "resolution": li.resolution_m,
        "min_range": li.min_range_m,
        "max_range": li.max_range_m,
        "h0": h,
        "takeoff": d.floor_m + TAKEOFF_CLEARANCE_M,
        "floor_contact": d.floor_m + CONTACT_TOL_M,
        "ceiling_contact": ceiling - CONTACT_TOL_M,
    }
    return [float(row[f]) for f in PLANT_FIELDS], [n_sub, int(li.delay_samples)]


def tail_mask(reference: np.ndarray, tail_ticks: int) -> np.ndarray:
    """True on the last ``tail_ticks`` ticks of every constant-setpoint hold, (R, T)."""
    ref = np.atleast_2d(reference)
    mask = np.zeros(ref.shape, bool)
    for r, row in enumerate(ref):
        ends = np.flatnonzero(np.diff(row) != 0).tolist() + [row.size - 1]
        start = 0
        for end in ends:
            mask[r, max(start, end + 1 - tail_ticks) : end + 1] = True
            start = end + 1
    return mask


def prepare_flights(
    params: BlimpParams | Sequence[BlimpParams],
    seeds: Sequence[int],
    references: Schedule | Sequence[Schedule] | np.ndarray,
    *,
    h0: float | Sequence[float] | None = None,
    dt: float = 0.1,
    tail_s: float = 10.0,
    force_n: np.ndarray | None = None,
) -> Flights:
    """R flights, one per seed: blimp ``params`` (one for all or one per seed), setpoints.

    ``references`` is one schedule for all, one per seed, or an array (T,) / (R, T) of
    setpoints, m. ``h0`` is the start altitude at rest (default: the first setpoint, as in
    ``run_closed_loop``). ``force_n`` (R, T), when given, replaces the constant net
    buoyancy per tick (buoyancy plus any disturbance, N): a helium leak or a gust.
    """
    seeds = list(seeds)
    n_rows = len(seeds)
    if n_rows == 0:
        raise ValueError("need at least one flight (one seed)")
    plist = [params] * n_rows if isinstance(params, BlimpParams) else list(params)
    if len(plist) != n_rows:
        raise ValueError(f"got {len(plist)} blimp parameter sets for {n_rows} seeds")
    if isinstance(references, Schedule):
        references = [references]
    if isinstance(references, np.ndarray):
        ref = np.atleast_2d(np.asarray(references, dtype=np.float64))
    else:
        for s in references:
            if abs(s.dt - dt) > 1e-12:
                raise ValueError(f"schedule dt {s.dt} differs from dt {dt}")
        lengths = {s.n for s in references}
        if len(lengths) != 1:
            raise ValueError(f"schedules differ in length: {sorted(lengths)} ticks")
        ref = np.stack([s.reference for s in references]).astype(np.float64)
    if ref.shape[0] == 1:
        ref = np.repeat(ref, n_rows, axis=0)
    if ref.shape[0] != n_rows or ref.shape[1] < 1:
        raise ValueError(f"references {ref.shape} do not match {n_rows} flights")
    n_t = ref.shape[1]
    starts = (
        ref[:, 0].tolist() if h0 is None
        else [float(h0)] * n_rows if np.isscalar(h0) else [float(v) for v in h0]
    )  # fmt: skip
    if len(starts) != n_rows:
        raise ValueError(f"got {len(starts)} start altitudes for {n_rows} flights")
    rows = [_plant_row(p, dt, s) for p, s in zip(plist, starts, strict=True)]
    if force_n is None:
        force = np.repeat(
            np.array([[p.dynamics.net_buoyancy_n] for p in plist], dtype=np.float64), n_t, axis=1
        )
    else:
        force = np.array(np.broadcast_to(force_n, (n_rows, n_t)), dtype=np.float64)
    air = np.empty((n_rows, n_t + 1))
    lid = np.empty((n_rows, n_t + 1))
    for r, (seed, p) in enumerate(zip(seeds, plist, strict=True)):
        air[r], lid[r] = noise_streams(seed, n_t, p.lidar.noise_sigma_m)
    return Flights(
        reference=np.ascontiguousarray(ref),
        tail=tail_mask(ref, max(1, round(tail_s / dt))),
        plant=np.array([r[0] for r in rows], dtype=np.float64),
        plant_int=np.array([r[1] for r in rows], dtype=np.int64),
        force_n=force,
        air_noise=air,
        lidar_noise=lid,
        dt=float(dt),
    )


# ---------------------------------------------------------------------------------------
# Controllers and the entry point


@dataclass
class FlightResult:
    """Per-job fitness ingredients and, when recorded, the traces; job (p, k)."""

    features: np.ndarray
    """(P, K, len(FEATURES)), see :data:`FEATURES`."""
    altitude: np.ndarray | None = None
    """True altitude h_k, (P, K, T), m."""
    measured: np.ndarray | None = None
    """Measured altitude y_k the controller saw, (P, K, T), m."""
    command: np.ndarray | None = None
    """Command u_k, (P, K, T), V."""
    assign: np.ndarray | None = None
    """Flight row each job flew, (P, K)."""

    def feature(self, name: str) -> np.ndarray:
        """One ingredient, (P, K)."""
        return self.features[..., FEATURES.index(name)]


_NET_ARRAYS = (
    "enc_w", "enc_b", "enc_tau", "enc_theta", "pair_w", "ff_t", "hid_tau_syn", "hid_tau",
    "hid_theta", "w_rec_t", "tau_th", "w_th_t", "th_floor", "dec_w", "dec_tau",
)  # fmt: skip


def _pack_nets(nets: list[tuple[NetSpec, np.ndarray] | None], n_pop: int) -> list[np.ndarray]:
    """The PD and integral nets as the kernel reads them: ``lay`` and the arrays of
    ``_NET_ARRAYS``, each with a leading net axis (absent nets are zeros, never stepped)."""
    specs = [n[0] for n in nets if n is not None]
    ne = max([s.n_enc for s in specs], default=2)
    nh = max([s.n_hid for s in specs], default=2)
    need_ff = any(s.connectivity == "full" for s in specs)
    need_rec = any(s.recurrent for s in specs)
    need_th = any(s.adaptive for s in specs)

    def z(*shape: int) -> np.ndarray:
        return np.zeros((2, n_pop, *shape))

    out = {
        "enc_w": z(ne), "enc_b": z(ne), "enc_tau": z(ne), "enc_theta": z(ne),
        "pair_w": z(nh, 2), "ff_t": z(ne, nh) if need_ff else np.zeros((2, 1, 1, 1)),
        "hid_tau_syn": z(nh), "hid_tau": z(nh), "hid_theta": z(nh),
        "w_rec_t": z(nh, nh) if need_rec else np.zeros((2, 1, 1, 1)),
        "tau_th": z(nh), "w_th_t": z(ne, nh) if need_th else np.zeros((2, 1, 1, 1)),
        "th_floor": np.zeros((2, n_pop)), "dec_w": z(nh), "dec_tau": np.zeros((2, n_pop)),
    }  # fmt: skip
    lay = np.zeros((2, 6 + 2 * nh), np.int64)
    for n, net in enumerate(nets):
        if net is None:
            continue
        spec, values = net
        d = dense(spec, spec.unflatten(values))
        e, h = spec.n_enc, spec.n_hid
        if "th_floor" in d:
            floor = np.broadcast_to(np.asarray(d["th_floor"], dtype=np.float64), (n_pop,))
        else:  # specs without a threshold floor field: no clamp
            floor = np.full(n_pop, float(getattr(spec, "floor_value", -np.inf)))
        rd = pair_blocks(h)
        is_pair = spec.connectivity == "pair"
        lay[n, :6] = (e, h, is_pair, spec.recurrent, spec.adaptive, 1)
        lay[n, 6 : 6 + 2 * h] = rd.ravel()
        for name in ("enc_w", "enc_b", "enc_tau", "enc_theta"):
            out[name][n, :, :e] = d[name]
        for name in ("hid_tau_syn", "hid_tau", "hid_theta", "tau_th", "dec_w"):
            out[name][n, :, :h] = d[name]
        out["th_floor"][n], out["dec_tau"][n] = floor, d["dec_tau"]
        if is_pair:
            out["pair_w"][n, :, :h] = d["w_h"][:, np.arange(h)[:, None], rd]
        else:  # by column: row j lists what encoding neuron j adds to each hidden neuron
            out["ff_t"][n, :, :e, :h] = np.swapaxes(d["w_h"], 1, 2)
        if spec.recurrent:
            out["w_rec_t"][n, :, :h, :h] = np.swapaxes(d["w_rec"], 1, 2)
        if spec.adaptive:
            out["w_th_t"][n, :, :e, :h] = np.swapaxes(d["w_th"], 1, 2)
    return [lay] + [np.ascontiguousarray(out[k]) for k in _NET_ARRAYS]


def _values(net: tuple[NetSpec, np.ndarray]) -> np.ndarray:
    spec, values = net
    values = np.atleast_2d(np.asarray(values, dtype=np.float64))
    if values.ndim != 2 or values.shape[-1] != spec.size:
        raise ValueError(f"expected (P, {spec.size}) parameter values, got {values.shape}")
    return values


def _pid_row(g: PIDGains, mode: str) -> list[float]:
    """kp, kd, ki*dt, i_clamp, PID-part saturation, derivative divisor, window, u_max."""
    part_umax = g.u_max if mode in ("pid", "pd") else 1e12  # in a sum the parts are unsaturated
    return [
        g.kp, g.kd, g.ki * g.dt, g.i_clamp, part_umax,
        g.derivative_window * g.dt, float(g.derivative_window), g.u_max,
    ]  # fmt: skip


def fly(
    mode: str,
    flights: Flights,
    *,
    pd: tuple[NetSpec, np.ndarray] | None = None,
    i: tuple[NetSpec, np.ndarray] | None = None,
    gains: PIDGains | Sequence[PIDGains] = REFERENCE_GAINS,
    assign: np.ndarray | None = None,
    record: bool = True,
    fast_thrust: bool = True,
) -> FlightResult:
    """Fly P controllers of ``mode`` on the prepared ``flights``; job (p, k) flies row
    ``assign[p, k]`` (default: every individual flies every row, K = R).

    ``pd`` / ``i`` are (spec, values (P, spec.size)) for the PD and integral nets the mode
    uses (``snn_pd``: pd; ``pd_snn_i``: i; ``snn_full``: both). ``gains`` (one, or one per
    individual) are the PID's for ``pid`` / ``pd`` / the PD part of ``pd_snn_i``, and
    ``gains.u_max`` saturates every mode's sum, as :func:`build_controller` does. With
    ``record=False`` only the (P, K, F) features are returned (no (P, K, T) traces).

    ``fast_thrust`` computes the shipped thrust law r^1.5 as r sqrt(r) (at most 1 ulp from
    ``pow``, which is 40 % of a tick's cost); ``False`` calls ``pow`` as ``Rotor`` does.
    """
    if mode not in MODES:
        raise ValueError(f"mode {mode!r} is not one of {MODES}")
    if flights.plant.ndim != 2 or flights.plant.shape[1] != len(PLANT_FIELDS):
        raise ValueError(f"flights.plant has shape {flights.plant.shape}: need (R, "
                         f"{len(PLANT_FIELDS)}) columns, PLANT_FIELDS (use prepare_flights)")
    use_pd_net = mode in ("snn_pd", "snn_full")
    use_i_net = mode in ("pd_snn_i", "snn_full")
    for name, need, given in (("pd", use_pd_net, pd), ("i", use_i_net, i)):
        if need and given is None:
            raise ValueError(f"mode {mode!r} needs the {name!r} net: pass {name}=(spec, values)")
    nets = [
        (pd[0], _values(pd)) if use_pd_net and pd is not None else None,
        (i[0], _values(i)) if use_i_net and i is not None else None,
    ]
    sizes = {n[1].shape[0] for n in nets if n is not None}
    glist = [gains] if isinstance(gains, PIDGains) else list(gains)
    if len(sizes) > 1:
        raise ValueError(f"the nets' populations differ in size: {sorted(sizes)}")
    n_pop = sizes.pop() if sizes else len(glist)
    if len(glist) == 1:
        glist = glist * n_pop
    if len(glist) != n_pop:
        raise ValueError(f"got {len(glist)} gain sets for {n_pop} individuals")
    for g in glist:
        if abs(g.dt - flights.dt) > 1e-12:
            raise ValueError(f"controller dt {g.dt} differs from the flights' dt {flights.dt}")
    pid_c = np.array([_pid_row(g, mode) for g in glist], dtype=np.float64)
    packed = _pack_nets(nets, n_pop)
    if assign is None:
        assign = np.broadcast_to(np.arange(flights.rows), (n_pop, flights.rows))
    assign = np.ascontiguousarray(assign, dtype=np.int64)
    if assign.ndim != 2 or assign.shape[0] != n_pop:
        raise ValueError(f"assign must be (P = {n_pop}, K), got {assign.shape}")
    if assign.size and (assign.min() < 0 or assign.max() >= flights.rows):
        raise ValueError(f"assign refers to flight rows outside 0..{flights.rows - 1}")
    n_k, n_t = assign.shape[1], flights.ticks
    shape = (n_pop, n_k, n_t) if record else (1, 1, 1)
    rec_h, rec_y, rec_u = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    feats = np.zeros((n_pop, n_k, _NF))
    if numba is None:
        raise ImportError("closed-loop flights need numba: pip install numba")
    from blimp_snn_core.population.numba_backend import prefer_workqueue

    prefer_workqueue()  # sleeping, not spinning, thread waits (see there)
    _kernel(
        pid_c, mode in ("pid", "pd", "pd_snn_i"), mode == "pid", *packed,
        assign, flights.reference, flights.tail, flights.plant, flights.plant_int,
        flights.force_n, flights.air_noise, flights.lidar_noise,
        fast_thrust, record, rec_h, rec_y, rec_u, feats,
    )  # fmt: skip
    if record:
        return FlightResult(feats, rec_h, rec_y, rec_u, assign)
    return FlightResult(feats, assign=assign)
