"""Population simulator on the CPU: a numba-compiled time loop, parallel over individuals.

Each (individual, sequence) pair runs as one independent job in a ``prange`` loop. The
kernel reads the flat parameter vectors itself (block offsets from the spec), so no dense
(P, N, N) arrays are built per call, and copies its individual's parameters once into
local arrays laid out for the loops that read them (weight matrices transposed so a
spiking neuron's outgoing weights are one contiguous row).

Why it is fast: spikes are 0.0 / 1.0 floats, so every per-neuron loop (encoding,
membrane, threshold, spike test) is branch-free and vectorises over neurons; the dense
sums (W^r, W^th, full W^h) are event-driven: the indices of the neurons that spiked are
gathered first (branch-free), then only their weight rows are added, and most neurons are
silent (W^r adds four spiking rows a pass, in the row-by-row loop's order). The pair
feed-forward input is two terms per neuron, or, where the encoders' index list exists
(W^th), the weights of the spiking encoders alone.

Exactness: the operation order matches :class:`blimp_snn_core.snn.SNN` term for term.
Each input (recurrent, feed-forward, threshold) is summed on its own before it is added to
the decayed state, as the reference's ``np.dot`` does, so a pair-connectivity input (two
terms, an order-free sum) is bit-identical to the reference (up to the sign of a zero,
which reaches no output); only the order *inside* the dense sums and the decoder's sum
differs from BLAS's, in the last bit. In float64 the spike trains are identical to the
reference (tests/test_population.py).
"""

from __future__ import annotations

import os
import platform
from typing import Any

import numpy as np

from blimp_snn_core.population import crew
from blimp_snn_core.spec import NetSpec

try:
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

if numba is not None:
    from llvmlite import ir
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def _fetch_add(typingctx, arr, idx, val):
        """Atomically add ``val`` to ``arr[idx]`` (int64) and return the value before: the
        crew's job counter (numba has no CPU atomics of its own)."""
        if not (isinstance(arr, numba.types.Array) and arr.dtype == numba.types.int64):
            return None
        sig = numba.types.int64(arr, numba.types.intp, numba.types.int64)

        def codegen(context, builder, signature, args):
            a, i, v = args
            ary = context.make_array(signature.args[0])(context, builder, a)
            ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [i])
            return builder.atomic_rmw("add", ptr, v, "seq_cst")

        return sig, codegen

    _X86 = platform.machine().lower() in ("x86_64", "amd64", "x86", "i686")

    @intrinsic
    def _mxcsr_read(typingctx):
        """The calling thread's x86 MXCSR (SSE/AVX control and status), or -1 elsewhere."""
        sig = numba.types.int64()

        def codegen(context, builder, signature, args):
            if not _X86:
                return context.get_constant(numba.types.int64, -1)
            i32, i8p = ir.IntType(32), ir.IntType(8).as_pointer()
            slot = cgutils.alloca_once(builder, i32)
            fn = builder.module.declare_intrinsic(
                "llvm.x86.sse.stmxcsr", fnty=ir.FunctionType(ir.VoidType(), [i8p]))
            builder.call(fn, [builder.bitcast(slot, i8p)])
            return builder.zext(builder.load(slot), ir.IntType(64))

        return sig, codegen

    @intrinsic
    def _mxcsr_write(typingctx, value):
        """Set the calling thread's x86 MXCSR to ``value`` (int64; nothing elsewhere)."""
        if not isinstance(value, numba.types.Integer):
            return None
        sig = numba.types.void(value)

        def codegen(context, builder, signature, args):
            if not _X86:
                return context.get_dummy_value()
            i32, i8p = ir.IntType(32), ir.IntType(8).as_pointer()
            slot = cgutils.alloca_once(builder, i32)
            builder.store(builder.trunc(args[0], i32), slot)
            fn = builder.module.declare_intrinsic(
                "llvm.x86.sse.ldmxcsr", fnty=ir.FunctionType(ir.VoidType(), [i8p]))
            builder.call(fn, [builder.bitcast(slot, i8p)])
            return context.get_dummy_value()

        return sig, codegen


FLUSH_BITS = 0x8040
"""MXCSR flush-to-zero (bit 15) and denormals-are-zero (bit 6)."""


def _flush_on(flush):  # pragma: no cover - numba-compiled
    """With ``flush`` (float32 kernels), make this thread treat subnormal numbers as 0 and
    return the MXCSR to restore (-1: nothing changed). Why: a silent neuron's state decays
    geometrically, and in float32 it reaches the subnormal range (< 1.2e-38) within a few
    hundred steps; every operation on a subnormal then takes a microcode assist (~100
    cycles): the float32 LIF/pair lane kernel measured 1.9x slower than float64 without the
    flush and 1.85x faster with it. Values below 1.2e-38 become 0, far below the
    thresholds (a spec's threshold floor keeps them >= 0.05; without a floor a threshold
    could itself decay that far), so spikes do not change; float64 kernels never flush
    (they stay bit-identical to the numpy reference). numba has no ``finally``: a job that
    raised (in practice only MemoryError) would leave its thread flushed."""
    if not flush:
        return -1
    old = _mxcsr_read()
    if old >= 0:
        _mxcsr_write(old | FLUSH_BITS)
    return old


def _flush_off(old):  # pragma: no cover - numba-compiled
    """Restore the MXCSR :func:`_flush_on` returned (the thread's other code, numpy or torch
    on the same thread, keeps IEEE subnormals)."""
    if old >= 0:
        _mxcsr_write(old)


# Order of the block offsets passed to the kernel (-1: the net lacks the block).
OFFSET_NAMES: tuple[str, ...] = (
    "enc_w", "enc_b", "enc_tau_mem", "enc_theta", "hid_w", "hid_tau_syn", "hid_tau_mem",
    "hid_theta", "hid_w_rec", "hid_tau_th", "hid_w_th", "dec_w", "dec_tau_mem",
)  # fmt: skip


def _require_numba() -> None:
    if numba is None:
        raise ImportError(
            "the numba backend needs numba: pip install numba (or use backend='torch')"
        )


def _add_rows(dst, mat, idx, n, zero):  # pragma: no cover - numba-compiled, inlined
    """``dst[i] = sum of mat[idx[q], i] for q < n``, added in q order from ``zero``, as the
    row-by-row loop does (so bit for bit its result), but four rows a pass over ``dst``: up
    to a quarter of its loads and stores (a remainder row takes a pass). The recurrent
    types' W^r sum: 1.03-1.13x a step per core (docs/benchmarks.md, fourteenth session);
    the feed-forward sums over the spiking encoders, fewer rows, measured 0.87-1.0x with
    it and keep their loops."""
    m = dst.shape[0]
    q = 0
    if n >= 4:
        r0, r1, r2, r3 = idx[0], idx[1], idx[2], idx[3]
        for i in range(m):
            dst[i] = (((zero + mat[r0, i]) + mat[r1, i]) + mat[r2, i]) + mat[r3, i]
        q = 4
    else:
        for i in range(m):
            dst[i] = zero
    while q + 3 < n:
        r0, r1, r2, r3 = idx[q], idx[q + 1], idx[q + 2], idx[q + 3]
        for i in range(m):
            dst[i] = (((dst[i] + mat[r0, i]) + mat[r1, i]) + mat[r2, i]) + mat[r3, i]
        q += 4
    while q < n:
        row = idx[q]
        for i in range(m):
            dst[i] += mat[row, i]
        q += 1


def _job(job, values, off, n_enc, n_hid, pair, th_floor, errors, out, rec_enc, rec_hid,
         record):  # pragma: no cover
    """One (individual, sequence) job of :func:`_kernel`: individual ``job // B``, sequence
    ``job % B`` (numba-compiled)."""
    n_seq, n_t = errors.shape
    dt = values.dtype
    one = np.ones(1, dt)[0]
    zero = np.zeros(1, dt)[0]
    floor = th_floor[0]
    has_rec = off[8] >= 0
    has_th = off[9] >= 0
    ne, nh = n_enc, n_hid
    p = job // n_seq
    b = job - p * n_seq
    x = values[p]
    # Parameters of individual p, as the loops read them.
    e_w, e_b = np.empty(ne, dt), np.empty(ne, dt)
    e_tau, e_th = np.empty(ne, dt), np.empty(ne, dt)
    for j in range(ne):
        k = j // 2
        w = x[off[0] + k]
        e_w[j] = w if j % 2 == 0 else -w
        e_b[j] = x[off[1] + k]
        e_tau[j] = x[off[2] + j]
        e_th[j] = x[off[3] + j]
    h_tsyn, h_tau, h_th = np.empty(nh, dt), np.empty(nh, dt), np.empty(nh, dt)
    d_w, tau_th = np.empty(nh, dt), np.zeros(nh, dt)
    for i in range(nh):
        h_tsyn[i] = x[off[5] + i]
        h_tau[i] = x[off[6] + i]
        h_th[i] = x[off[7] + i]
        d_w[i] = x[off[11] + i]
        if has_th:
            tau_th[i] = x[off[9] + i]
    d_tau = x[off[12]]
    # Pair: hidden i reads encoders 2(i//2) (weight w0) and 2(i//2)+1 (weight w1).
    # Full (and W^th, W^r): transposed, row j = the weights leaving neuron j.
    w01 = np.empty((2, nh), dt)  # (rows by encoder parity, for the sparse pair input)
    w0, w1 = w01[0], w01[1]
    ff_t = np.empty((ne if not pair else 1, nh), dt)
    if pair:
        for i in range(nh):
            w0[i] = x[off[4] + 2 * i]
            w1[i] = x[off[4] + 2 * i + 1]
    else:
        for i in range(nh):
            for j in range(ne):
                ff_t[j, i] = x[off[4] + i * ne + j]
    rec_t = np.empty((nh if has_rec else 1, nh), dt)
    if has_rec:
        for i in range(nh):
            for j in range(nh):
                rec_t[j, i] = x[off[8] + i * nh + j]
    th_t = np.empty((ne if has_th else 1, nh), dt)
    if has_th:
        for i in range(nh):
            for j in range(ne):
                th_t[j, i] = x[off[10] + i * ne + j]
    # State: zeros, thresholds at their base. Spikes are 0.0 / 1.0.
    v_e, s_e = np.zeros(ne, dt), np.zeros(ne, dt)
    i_h, v_h, s_h = np.zeros(nh, dt), np.zeros(nh, dt), np.zeros(nh, dt)
    th = h_th.copy()
    ff, rec, th_in = np.zeros(nh, dt), np.zeros(nh, dt), np.zeros(nh, dt)
    ds = np.zeros(nh, dt)
    idx_e = np.zeros(ne, np.int64)
    idx_h = np.zeros(nh, np.int64)
    n_sh = 0
    y = zero
    for t in range(n_t):
        e = errors[b, t]
        # Encoding (tau_syn = 0): v = (tau v - s_{t-1} theta) + (w e + b).
        for j in range(ne):
            v = e_tau[j] * v_e[j] - s_e[j] * e_th[j] + (e_w[j] * e + e_b[j])
            v_e[j] = v
            s_e[j] = one if v > e_th[j] else zero
        n_se = 0
        if has_th or not pair:
            for j in range(ne):  # indices of the encoders that spiked (branch-free)
                idx_e[n_se] = j
                n_se += s_e[j] > zero
        # Recurrent input: the previous tick's hidden spikes, summed on its own.
        if has_rec:
            _add_rows(rec, rec_t, idx_h, n_sh, zero)
        # Feed-forward input, summed on its own. Pair: hidden 2k and 2k+1 read encoders 2k
        # (w0) and 2k+1 (w1). Where the encoders' index list exists (W^th), only the
        # spiking encoders' weights are added, from zero in encoder order: w0 s_a + w1 s_b
        # is then 0 + w0 + w1 (exact, then the one rounding of the dense form), or one of
        # them, or zero: the dense form's values for finite weights but for the sign of a
        # zero, which reaches no output (spike tests compare, the decoder sums d_w s). An
        # infinite weight of a silent encoder gave NaN (inf * 0) and now adds nothing, as
        # the full types' sums always did; training clips, and net files are checked
        # finite and in bounds. Measured 1.12-1.17x a step per core (IWTA/pair,
        # R-IWTA/pair); building the list for the others costs more than it saves (0.82x
        # LIF/pair, 0.94x R-LIF/pair).
        if pair and has_th:
            for i in range(nh):
                ff[i] = zero
            for q in range(n_se):
                j = idx_e[q]
                i0 = j - (j & 1)
                ff[i0] += w01[j & 1, i0]
                ff[i0 + 1] += w01[j & 1, i0 + 1]
        elif pair:
            for k in range(nh // 2):
                sa, sb = s_e[2 * k], s_e[2 * k + 1]
                i0, i1 = 2 * k, 2 * k + 1
                ff[i0] = w0[i0] * sa + w1[i0] * sb
                ff[i1] = w0[i1] * sa + w1[i1] * sb
        elif has_th:  # both sums over the same spiking encoders, in one pass
            for i in range(nh):
                ff[i] = zero
                th_in[i] = zero
            for q in range(n_se):
                row = idx_e[q]
                for i in range(nh):
                    ff[i] += ff_t[row, i]
                    th_in[i] += th_t[row, i]
        else:
            for i in range(nh):
                ff[i] = zero
            for q in range(n_se):
                row = idx_e[q]
                for i in range(nh):
                    ff[i] += ff_t[row, i]
        if has_th and pair:
            for i in range(nh):
                th_in[i] = zero
            for q in range(n_se):
                row = idx_e[q]
                for i in range(nh):
                    th_in[i] += th_t[row, i]
        # Current, membrane (soft reset by the threshold crossed at t-1), threshold and
        # spike in one elementwise pass (each element's operations in the reference's
        # order), written out per case: one loop with the loop-invariant has_rec / has_th
        # tests inside measured 0.87-0.99x of these four (LLVM did not unswitch it as
        # well). Then the serial decoder sum, and the spike index list where W^r needs it
        # (skipping it for the other types: 1.17-1.33x, docs/benchmarks.md).
        if has_rec and has_th:
            for i in range(nh):
                c = h_tsyn[i] * i_h[i] + rec[i] + ff[i]
                i_h[i] = c
                v = h_tau[i] * v_h[i] - s_h[i] * th[i] + c
                v_h[i] = v
                nt = (th[i] - h_th[i]) * tau_th[i] + h_th[i] + th_in[i]
                nt = nt if nt > floor else floor
                th[i] = nt
                s = one if v > nt else zero
                s_h[i] = s
                ds[i] = d_w[i] * s
        elif has_rec:
            for i in range(nh):
                c = h_tsyn[i] * i_h[i] + rec[i] + ff[i]
                i_h[i] = c
                v = h_tau[i] * v_h[i] - s_h[i] * th[i] + c
                v_h[i] = v
                s = one if v > th[i] else zero
                s_h[i] = s
                ds[i] = d_w[i] * s
        elif has_th:
            for i in range(nh):
                c = h_tsyn[i] * i_h[i] + ff[i]
                i_h[i] = c
                v = h_tau[i] * v_h[i] - s_h[i] * th[i] + c
                v_h[i] = v
                nt = (th[i] - h_th[i]) * tau_th[i] + h_th[i] + th_in[i]
                nt = nt if nt > floor else floor
                th[i] = nt
                s = one if v > nt else zero
                s_h[i] = s
                ds[i] = d_w[i] * s
        else:
            for i in range(nh):
                c = h_tsyn[i] * i_h[i] + ff[i]
                i_h[i] = c
                v = h_tau[i] * v_h[i] - s_h[i] * th[i] + c
                v_h[i] = v
                s = one if v > th[i] else zero
                s_h[i] = s
                ds[i] = d_w[i] * s
        acc = zero
        if has_rec:  # (the spike index list feeds W^r only)
            n_sh = 0
            for i in range(nh):
                acc += ds[i]
                idx_h[n_sh] = i
                n_sh += s_h[i] > zero
        else:
            for i in range(nh):
                acc += ds[i]
        y = d_tau * y + acc
        out[p, b, t] = y
        if record:
            for j in range(ne):
                rec_enc[p, b, t, j] = s_e[j] > zero
            for i in range(nh):
                rec_hid[p, b, t, i] = s_h[i] > zero


def _kernel(values, off, n_enc, n_hid, pair, th_floor, errors, out, rec_enc, rec_hid, record,
            flush):
    """Run all jobs: ``values`` (P, size) in the output dtype, ``errors`` (B, T).

    ``th_floor`` is a one-element array in that dtype (a float64 scalar would promote
    float32 arithmetic); ``flush``: subnormals as 0 during each job (:func:`_flush_on`)."""
    for job in numba.prange(values.shape[0] * errors.shape[0]):
        old = _flush_on(flush)
        _job(job, values, off, n_enc, n_hid, pair, th_floor, errors, out, rec_enc, rec_hid, record)
        _flush_off(old)


LANE_BYTES = 32
"""Bytes of one lane group: the lane kernel takes ``LANE_BYTES // itemsize`` individuals
per job (:func:`lanes_for`: 4 in float64, 8 in float32), one 256-bit vector. Why not more:
a job's parameters and states were 17 arrays of n * lanes values (44 KB for 40 + 40
neurons at 8 float64 lanes; 16 since), more than the 32 KB L1 data cache of the AMD
EPYC (Zen 3, AVX2) this was measured on; at 4 float64 lanes (22 KB, 20 since) the job ran
1.25-1.27x faster per individual (one core, same run), and 2 lanes gave up SIMD width
(0.84x of 4). In float32, 8 lanes are the same 22 KB (20 since) and beat 4 and 16.
The AVX-512 machine of earlier sessions had a 48 KB L1, which 8 float64 lanes just
fitted; 4 lanes fit both (docs/benchmarks.md, eleventh session)."""

LANES = LANE_BYTES // 8
"""Lanes of a float64 job (the default precision); :func:`lanes_for` for any."""

SCALAR_COST = 1.95
"""An individual in the per-individual kernel costs about this many lane slots (LIF/pair,
one core, one run: 20.4 M/s in 4 float64 lanes against 10.4 M/s per individual, 1.95;
23.3 against 9.2 M/s in float32, 2.5; 8 float64 lanes had 22 against 11.5, 1.9). Only
the speed depends on it: both kernels give the same numbers."""


def lanes_for(dtype: Any) -> int:
    """Individuals per lane job for ``dtype`` (float64 4, float32 8: :data:`LANE_BYTES`)."""
    size = np.dtype(dtype).itemsize
    if size not in (4, 8):
        raise ValueError(f"the lane kernel runs float32 or float64, not {np.dtype(dtype)}")
    return LANE_BYTES // size


def lane_share(n_pop: int, threads: int, lanes: int = LANES, seqs: int = 1) -> int:
    """How many individuals (a multiple of ``lanes``) the lane kernel should take; the
    rest run in the per-individual kernel, which gives the same numbers bit for bit.

    Why: a lane block costs the same however many of its lanes are real, and the jobs
    (blocks x ``seqs`` sequences) are split evenly over the threads. With P = 50, one
    sequence, 2 threads and 8 lanes, 7 blocks put 4 on one thread (32 lane slots against
    25 real individuals); 6 full blocks and the 2 left over one by one cost 24 + 1.95
    slots (4 lanes: 28 against 24 + 1.95). The rule compares the two by that cost model
    (the second launch is not counted).
    """
    full, rest = divmod(n_pop, lanes)
    if rest == 0:
        return n_pop
    threads, seqs = max(1, threads), max(1, seqs)
    one_launch = -(-(full + 1) * seqs // threads) * lanes
    split = -(-full * seqs // threads) * lanes + -(-rest * seqs // threads) * SCALAR_COST
    return full * lanes if split < one_launch else n_pop


def _lane_job(job, values_t, off, n_enc, errors, out, n_pop):  # pragma: no cover
    """One (block, sequence) job of :func:`_kernel_lanes`: block ``job // B``, sequence
    ``job % B`` (numba-compiled), for the block's lane count (:func:`lanes_for`)."""
    if values_t.shape[2] == 4:
        _lane_body(job, values_t, off, n_enc, errors, out, n_pop, 4)
    elif values_t.shape[2] == 8:
        _lane_body(job, values_t, off, n_enc, errors, out, n_pop, 8)
    else:  # (to_lanes makes only these; anything else would index past the blocks)
        raise ValueError("lane blocks hold 4 or 8 individuals")


def _lane_body(job, values_t, off, n_enc, errors, out, n_pop, L):  # pragma: no cover
    """:func:`_lane_job`'s work for ``L`` lanes (4 or 8), inlined there with ``L`` a
    constant, so the decoder's accumulators unroll and the ``L == 8`` branches fold.

    The membranes and the synaptic current are kept as the next tick's decay-and-reset
    terms (``r_e = tau_e v - s theta_e``, ``r_i = tau_syn i``, ``r_v = tau v - s theta``),
    computed at the end of each tick from the same operands the scalar kernel uses at the
    start of the next, so every value is the same; two arrays fewer are loaded and
    stored a tick (1.04-1.07x, one core, same run)."""
    n_seq, n_t = errors.shape
    dt = values_t.dtype
    one = np.ones(1, dt)[0]
    zero = np.zeros(1, dt)[0]
    n = n_enc  # pair: n_hid == n_enc
    half = n // 2
    m_all, m_half = n * L, half * L
    blk = job // n_seq
    b = job - blk * n_seq
    x = values_t[blk]
    e_w, e_b = np.empty(m_all, dt), np.empty(m_all, dt)
    e_tau, e_th = np.empty(m_all, dt), np.empty(m_all, dt)
    h_tsyn, h_tau, h_th = np.empty(m_all, dt), np.empty(m_all, dt), np.empty(m_all, dt)
    d_w, w0, w1 = np.empty(m_all, dt), np.empty(m_all, dt), np.empty(m_all, dt)
    for j in range(n):
        k, par = j // 2, j % 2
        row = (par * half + k) * L  # flat position of neuron j
        for q in range(L):
            w = x[off[0] + k, q]
            e_w[row + q] = w if par == 0 else -w
            e_b[row + q] = x[off[1] + k, q]
            e_tau[row + q] = x[off[2] + j, q]
            e_th[row + q] = x[off[3] + j, q]
            h_tsyn[row + q] = x[off[5] + j, q]
            h_tau[row + q] = x[off[6] + j, q]
            h_th[row + q] = x[off[7] + j, q]
            d_w[row + q] = x[off[11] + j, q]
            w0[row + q] = x[off[4] + 2 * j, q]
            w1[row + q] = x[off[4] + 2 * j + 1, q]
    d_tau = np.empty(L, dt)
    for q in range(L):
        d_tau[q] = x[off[12], q]
    s_e, ff, ds = np.zeros(m_all, dt), np.zeros(m_all, dt), np.zeros(m_all, dt)
    r_e, r_i, r_v = np.empty(m_all, dt), np.empty(m_all, dt), np.empty(m_all, dt)
    for f in range(m_all):  # the first tick's decay-and-reset terms, from the zero state
        r_e[f] = e_tau[f] * zero - zero * e_th[f]
        r_i[f] = h_tsyn[f] * zero
        r_v[f] = h_tau[f] * zero - zero * h_th[f]
    y = np.zeros(L, dt)
    n_here = min(L, n_pop - blk * L)
    for t in range(n_t):
        e = errors[b, t]
        for f in range(m_all):
            v = r_e[f] + (e_w[f] * e + e_b[f])
            s = one if v > e_th[f] else zero
            s_e[f] = s
            r_e[f] = e_tau[f] * v - s * e_th[f]
        for f in range(m_half):  # pair input: encoders 2k (evens) and 2k+1 (odds)
            sa, sb = s_e[f], s_e[m_half + f]
            ff[f] = w0[f] * sa + w1[f] * sb
            ff[m_half + f] = w0[m_half + f] * sa + w1[m_half + f] * sb
        for f in range(m_all):
            cur = r_i[f] + ff[f]
            r_i[f] = h_tsyn[f] * cur
            v = r_v[f] + cur
            s = one if v > h_th[f] else zero
            r_v[f] = h_tau[f] * v - s * h_th[f]
            ds[f] = d_w[f] * s
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = zero
        for i in range(n):  # decoder: neuron order 0, 1, 2, ... as the scalar kernel
            r = ((i % 2) * half + i // 2) * L
            a0 += ds[r]
            a1 += ds[r + 1]
            a2 += ds[r + 2]
            a3 += ds[r + 3]
            if L == 8:
                a4 += ds[r + 4]
                a5 += ds[r + 5]
                a6 += ds[r + 6]
                a7 += ds[r + 7]
        y[0] = d_tau[0] * y[0] + a0
        y[1] = d_tau[1] * y[1] + a1
        y[2] = d_tau[2] * y[2] + a2
        y[3] = d_tau[3] * y[3] + a3
        if L == 8:
            y[4] = d_tau[4] * y[4] + a4
            y[5] = d_tau[5] * y[5] + a5
            y[6] = d_tau[6] * y[6] + a6
            y[7] = d_tau[7] * y[7] + a7
        for q in range(n_here):
            out[blk * L + q, b, t] = y[q]


def _kernel_lanes(values_t, off, n_enc, errors, out, n_pop, flush):
    """LIF with pair connectivity, L individuals per job along the innermost axis.

    ``values_t`` is (n_blocks, size, L), L = :func:`lanes_for` its dtype: parameters with
    the population innermost (structure of arrays). Each layer's state is one flat array
    of n * L values,
    neurons ordered evens first, then odds (a pair's two hidden neurons read the same two
    encoders, 2k and 2k+1), so every update, the pair input included, is one long
    elementwise loop that vectorises across individuals, and the decoder's per-individual
    sum runs in L register accumulators over the products d_w * s stored by the
    vectorised loop (no sum across a vector). Each lane does the
    scalar kernel's operations in the same order, the decoder's included, so the results
    equal :func:`_kernel`'s bit for bit. (W^r and W^th are dense sums: there the
    event-driven per-individual kernel is cheaper than dense lanes.)
    """
    n_blk = values_t.shape[0]
    n_seq = errors.shape[0]
    for job in numba.prange(n_blk * n_seq):
        old = _flush_on(flush)
        _lane_job(job, values_t, off, n_enc, errors, out, n_pop)
        _flush_off(old)


def _kernel_take(counter, n_lane_jobs, n_jobs, values_t, n_lane, values, off, n_enc,
                 n_hid, pair, th_floor, errors, out, rest_out, rec_enc, rec_hid,
                 record, flush):  # pragma: no cover
    """A crew member (:mod:`blimp_snn_core.population.crew`): take job numbers from the
    shared ``counter`` until none is left; jobs below ``n_lane_jobs`` are lane blocks of
    the first ``n_lane`` individuals (``values_t``, into ``out``), the rest per-individual
    jobs of ``values`` (the others, into ``rest_out``). Serial and GIL-free (numba).
    ``flush``: subnormals as 0 until it returns (:func:`_flush_on`)."""
    old = _flush_on(flush)
    while True:
        j = _fetch_add(counter, 0, 1)
        if j >= n_jobs:
            _flush_off(old)
            return
        if j < n_lane_jobs:
            _lane_job(j, values_t, off, n_enc, errors, out, n_lane)
        else:
            _job(j - n_lane_jobs, values, off, n_enc, n_hid, pair, th_floor, errors, rest_out,
                 rec_enc, rec_hid, record)  # fmt: skip


_compiled = None
_compiled_lanes = None
_compiled_take = None


def prefer_workqueue() -> None:
    """Give numba's parallel loops ``workqueue`` threads unless the user chose a layer
    (NUMBA_THREADING_LAYER). They run the closed-loop flights, and the population kernels
    when that variable is set (else those run on the crew, :func:`use_crew`). numba's
    default is OpenMP, whose threads spin while they wait, at the end of every parallel
    region too: with more runnable threads than cores (training runs side by side) a
    spinning thread holds the core the thread it waits for needs, and a PD-LIF generation
    took 30-40 ms of wall and of CPU instead of 7.5 (2 cores, 2 other jobs). workqueue
    threads sleep while they wait. OMP_WAIT_POLICY=passive would do the same, but libgomp
    reads it once, when torch loads it, before this module runs. Limit: workqueue refuses
    launches from two threads at once (the project launches from one; Ray tasks are
    processes). Results do not depend on the layer: each job is computed on its own. Set
    before the first parallel launch (asking numba for its thread count launches)."""
    if "NUMBA_THREADING_LAYER" not in os.environ and numba.config.THREADING_LAYER == "default":
        numba.config.THREADING_LAYER = "workqueue"


def _jit_jobs() -> None:
    """Compile the per-job functions the kernels call (their globals, by name)."""
    g = globals()
    if not isinstance(g["_lane_body"], numba.core.dispatcher.Dispatcher):  # (before its caller)
        g["_lane_body"] = numba.njit(cache=True, nogil=True, inline="always")(g["_lane_body"])
    if not isinstance(g["_add_rows"], numba.core.dispatcher.Dispatcher):  # (before _job)
        g["_add_rows"] = numba.njit(cache=True, nogil=True, inline="always")(g["_add_rows"])
    for name in ("_job", "_lane_job", "_flush_on", "_flush_off"):
        if not isinstance(g[name], numba.core.dispatcher.Dispatcher):
            g[name] = numba.njit(cache=True, nogil=True)(g[name])


def _get_kernel():
    global _compiled
    _require_numba()
    prefer_workqueue()
    if _compiled is None:
        _jit_jobs()
        _compiled = numba.njit(parallel=True, cache=True, nogil=True)(_kernel)
    return _compiled


def _get_lane_kernel():
    global _compiled_lanes
    _require_numba()
    prefer_workqueue()
    if _compiled_lanes is None:
        _jit_jobs()
        _compiled_lanes = numba.njit(parallel=True, cache=True, nogil=True)(_kernel_lanes)
    return _compiled_lanes


def _get_take_kernel():
    global _compiled_take
    _require_numba()
    if _compiled_take is None:
        _jit_jobs()
        _compiled_take = numba.njit(cache=True, nogil=True)(_kernel_take)
    return _compiled_take


def use_crew() -> bool:
    """Share a call's jobs between the caller and helper threads (:mod:`crew`), unless the
    user chose numba's own threads with NUMBA_THREADING_LAYER (then its parallel loops;
    spinning OpenMP threads measured fastest for one job alone, docs/benchmarks.md)."""
    return "NUMBA_THREADING_LAYER" not in os.environ


def to_lanes(values: np.ndarray, lanes: int | None = None) -> np.ndarray:
    """(P, size) -> (ceil(P / lanes), size, lanes); padding lanes repeat the last individual
    (valid parameters: no NaN or subnormal slow paths), their outputs are dropped."""
    lanes = lanes_for(values.dtype) if lanes is None else lanes
    if lanes not in (4, 8):
        raise ValueError(f"the lane kernel takes 4 or 8 lanes, not {lanes}")
    n_pop, size = values.shape
    n_blk = -(-n_pop // lanes)
    out = np.empty((n_blk, size, lanes), values.dtype)
    full = n_pop // lanes
    out[:full] = values[: full * lanes].reshape(full, lanes, size).transpose(0, 2, 1)
    if full < n_blk:  # the last block: its individuals, then copies of the last one
        rest = n_pop - full * lanes
        out[full, :, :rest] = values[full * lanes :].T
        out[full, :, rest:] = values[-1][:, None]
    return out


def _crew_call(values, errors, off, n_enc, n_hid, pair, floor, out, rec_enc, rec_hid, record,
               n_lane, threads) -> None:
    """One call's jobs (lane blocks of the first ``n_lane`` individuals first, the larger
    jobs, then one per remaining individual and sequence) shared by the crew."""
    n_pop, n_seq = values.shape[0], errors.shape[0]
    values_t = (to_lanes(values[:n_lane]) if n_lane
                else np.zeros((1, 1, lanes_for(values.dtype)), values.dtype))  # fmt: skip
    n_lane_jobs = values_t.shape[0] * n_seq if n_lane else 0
    n_jobs = n_lane_jobs + (n_pop - n_lane) * n_seq
    if record:  # (rows of the individuals run one by one, as their outputs)
        rec_enc, rec_hid = rec_enc[n_lane:], rec_hid[n_lane:]
    args = (np.zeros(1, np.int64), n_lane_jobs, n_jobs, values_t, n_lane, values[n_lane:], off,
            n_enc, n_hid, pair, floor, errors, out, out[n_lane:], rec_enc, rec_hid,
            record, values.dtype == np.float32)  # fmt: skip
    take = _get_take_kernel()
    crew.run(lambda: take(*args), min(threads, n_jobs))


def offsets(spec: NetSpec) -> np.ndarray:
    """Start of each parameter block in the flat vector, in :data:`OFFSET_NAMES` order."""
    have = {b.name: b.start for b in spec.blocks}
    return np.array([have.get(n, -1) for n in OFFSET_NAMES], dtype=np.int64)


def simulate(
    spec: NetSpec,
    values: np.ndarray,
    errors: np.ndarray,
    *,
    dtype: type = np.float64,
    record: bool = False,
    lanes: bool | None = None,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Run P networks (flat parameter values, (P, spec.size)) on B sequences of T steps.

    ``lanes`` picks the population-innermost kernel (default: for LIF/pair when not
    recording; its outputs equal the per-individual kernel's bit for bit); the individuals
    left over from its blocks may run one by one (:func:`lane_share`). The jobs run on the
    crew (:func:`use_crew`) or on numba's parallel loops. Returns the
    outputs (P, B, T) and, when ``record``, the encoding and hidden spike trains
    (P, B, T, n_enc) and (P, B, T, n_hid) as booleans.
    """
    values = np.ascontiguousarray(np.atleast_2d(values), dtype=dtype)
    errors = np.ascontiguousarray(np.atleast_2d(errors), dtype=dtype)
    n_pop = values.shape[0]
    n_seq, n_t = errors.shape
    ne, nh = spec.n_enc, spec.n_hid
    out = np.empty((n_pop, n_seq, n_t), dtype=dtype)
    shp_e = (n_pop, n_seq, n_t, ne) if record else (1, 1, 1, 1)
    shp_h = (n_pop, n_seq, n_t, nh) if record else (1, 1, 1, 1)
    rec_enc, rec_hid = np.zeros(shp_e, np.bool_), np.zeros(shp_h, np.bool_)
    if lanes is None or record:  # (the lane kernel records no spikes)
        lanes = not record and spec.hidden == "lif" and spec.connectivity == "pair"
    floor = np.full(1, spec.floor_value, dtype=dtype)
    pair, off = spec.connectivity == "pair", offsets(spec)
    _require_numba()
    prefer_workqueue()  # (before asking for the thread count: asking launches numba's pool)
    threads = numba.get_num_threads()
    n_lane = lane_share(n_pop, threads, lanes=lanes_for(dtype), seqs=n_seq) if lanes else 0
    if use_crew():
        _crew_call(values, errors, off, ne, nh, pair, floor, out, rec_enc, rec_hid, record,
                   n_lane, threads)  # fmt: skip
    else:
        flush = values.dtype == np.float32
        if n_lane:
            _get_lane_kernel()(to_lanes(values[:n_lane]), off, ne, errors, out[:n_lane],
                               n_lane, flush)  # fmt: skip
        if n_lane < n_pop:  # (lanes: the few left over, one by one; the same numbers)
            _get_kernel()(values[n_lane:], off, ne, nh, pair, floor, errors, out[n_lane:],
                          rec_enc, rec_hid, record, flush)  # fmt: skip
    if record:
        return out, rec_enc, rec_hid
    return out, None, None
