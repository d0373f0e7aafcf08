r"""The training loss of paper eq. (5): :math:`L(u, \hat u) = MAE(u, \hat u) + (1 - \rho)`.

MAE keeps transients from dominating (the paper found MSE gave more steady-state
oscillation); the Pearson term rewards getting the sign and shape right. Batched: ``u``
may carry leading population/sequence axes that broadcast against ``target``; the
reduction is over the last (time) axis.

Constant signals: Pearson's rho is undefined when either signal has zero variance.
Here rho is then 0 ("no evidence of correlation"), so the loss is MAE + 1: a flat
output is never rewarded for correlation it does not have, and the loss stays finite.
A signal counts as constant when its standard deviation is below 1e-12 of its scale,
so round-off in the mean of a constant signal does not produce a spurious rho.

Units: the loss is computed on the signals as given (volts in this project). The paper
does not state the unit of its Table II losses; see docs/ for how comparisons are made.
"""

from __future__ import annotations

import numpy as np

_REL_FLAT = 1e-12


def pearson(u: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Pearson correlation over the last axis; 0 where either signal is constant."""
    u, target = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(target, np.float64))
    du = u - u.mean(axis=-1, keepdims=True)
    dt = target - target.mean(axis=-1, keepdims=True)
    su = np.sqrt(np.mean(du * du, axis=-1))
    st = np.sqrt(np.mean(dt * dt, axis=-1))
    cov = np.mean(du * dt, axis=-1)
    flat_u = su <= _REL_FLAT * np.maximum(1.0, np.max(np.abs(u), axis=-1))
    flat_t = st <= _REL_FLAT * np.maximum(1.0, np.max(np.abs(target), axis=-1))
    ok = ~(flat_u | flat_t)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(ok, cov / np.where(ok, su * st, 1.0), 0.0)
    return np.clip(rho, -1.0, 1.0)


def mae(u: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Mean absolute error over the last axis."""
    return np.mean(np.abs(np.asarray(u, np.float64) - np.asarray(target, np.float64)), axis=-1)


def loss(u: np.ndarray, target: np.ndarray) -> np.ndarray:
    """MAE + (1 - Pearson) over the last axis (paper eq. 5)."""
    return mae(u, target) + (1.0 - pearson(u, target))


# -- compiled batch loss: the same numbers as :func:`loss`, bit for bit ---------------------
#
# numpy sums a contiguous axis pairwise (``DOUBLE_pairwise_sum``): under 8 terms a plain
# loop; up to 128 terms eight accumulators, combined as ((r0+r1)+(r2+r3))+((r4+r5)+(r6+r7)),
# then the rest in order; above that the two halves, split at a multiple of 8, recursively.
# ``np.mean`` is that sum added onto 0.0, divided by n. The two functions below run that
# summation for two sums at once (leaves of at most 128 terms, combined by a plan in the
# tree order of the recursion), each term computed on the fly exactly as numpy's
# elementwise pass computes it (numba without fastmath: no FMA, no reassociation).


def _leaf_sum_absdiff(u, t, lo, n):  # pragma: no cover - numba-compiled
    """One leaf (n <= 128) of the pairwise sums of ``u`` and of ``|u - t|`` over
    ``lo:lo+n``, eight accumulators (numpy's unrolling)."""
    if n < 8:
        a = b = 0.0
        for i in range(lo, lo + n):
            ta = u[i]
            tb = abs(u[i] - t[i])
            a += ta
            b += tb
        return a, b
    a0 = u[lo + 0]
    b0 = abs(u[lo + 0] - t[lo + 0])
    a1 = u[lo + 1]
    b1 = abs(u[lo + 1] - t[lo + 1])
    a2 = u[lo + 2]
    b2 = abs(u[lo + 2] - t[lo + 2])
    a3 = u[lo + 3]
    b3 = abs(u[lo + 3] - t[lo + 3])
    a4 = u[lo + 4]
    b4 = abs(u[lo + 4] - t[lo + 4])
    a5 = u[lo + 5]
    b5 = abs(u[lo + 5] - t[lo + 5])
    a6 = u[lo + 6]
    b6 = abs(u[lo + 6] - t[lo + 6])
    a7 = u[lo + 7]
    b7 = abs(u[lo + 7] - t[lo + 7])
    i = lo + 8
    stop = lo + n - n % 8
    while i < stop:
        a0 += u[i]
        b0 += abs(u[i] - t[i])
        a1 += u[i + 1]
        b1 += abs(u[i + 1] - t[i + 1])
        a2 += u[i + 2]
        b2 += abs(u[i + 2] - t[i + 2])
        a3 += u[i + 3]
        b3 += abs(u[i + 3] - t[i + 3])
        a4 += u[i + 4]
        b4 += abs(u[i + 4] - t[i + 4])
        a5 += u[i + 5]
        b5 += abs(u[i + 5] - t[i + 5])
        a6 += u[i + 6]
        b6 += abs(u[i + 6] - t[i + 6])
        a7 += u[i + 7]
        b7 += abs(u[i + 7] - t[i + 7])
        i += 8
    a = ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7))
    b = ((b0 + b1) + (b2 + b3)) + ((b4 + b5) + (b6 + b7))
    while i < lo + n:
        ta = u[i]
        tb = abs(u[i] - t[i])
        a += ta
        b += tb
        i += 1
    return a, b


def _leaf_sq_cov(u, m, dt, lo, n):  # pragma: no cover - numba-compiled
    """One leaf (n <= 128) of the pairwise sums of ``(u - m)^2`` and ``(u - m) dt``."""
    if n < 8:
        a = b = 0.0
        for i in range(lo, lo + n):
            d = u[i] - m
            ta = d * d
            tb = d * dt[i]
            a += ta
            b += tb
        return a, b
    d = u[lo + 0] - m
    a0 = d * d
    b0 = d * dt[lo + 0]
    d = u[lo + 1] - m
    a1 = d * d
    b1 = d * dt[lo + 1]
    d = u[lo + 2] - m
    a2 = d * d
    b2 = d * dt[lo + 2]
    d = u[lo + 3] - m
    a3 = d * d
    b3 = d * dt[lo + 3]
    d = u[lo + 4] - m
    a4 = d * d
    b4 = d * dt[lo + 4]
    d = u[lo + 5] - m
    a5 = d * d
    b5 = d * dt[lo + 5]
    d = u[lo + 6] - m
    a6 = d * d
    b6 = d * dt[lo + 6]
    d = u[lo + 7] - m
    a7 = d * d
    b7 = d * dt[lo + 7]
    i = lo + 8
    stop = lo + n - n % 8
    while i < stop:
        d = u[i] - m
        a0 += d * d
        b0 += d * dt[i]
        d = u[i + 1] - m
        a1 += d * d
        b1 += d * dt[i + 1]
        d = u[i + 2] - m
        a2 += d * d
        b2 += d * dt[i + 2]
        d = u[i + 3] - m
        a3 += d * d
        b3 += d * dt[i + 3]
        d = u[i + 4] - m
        a4 += d * d
        b4 += d * dt[i + 4]
        d = u[i + 5] - m
        a5 += d * d
        b5 += d * dt[i + 5]
        d = u[i + 6] - m
        a6 += d * d
        b6 += d * dt[i + 6]
        d = u[i + 7] - m
        a7 += d * d
        b7 += d * dt[i + 7]
        i += 8
    a = ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7))
    b = ((b0 + b1) + (b2 + b3)) + ((b4 + b5) + (b6 + b7))
    while i < lo + n:
        d = u[i] - m
        ta = d * d
        tb = d * dt[i]
        a += ta
        b += tb
        i += 1
    return a, b


def _pairwise_plan(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """numpy's pairwise summation tree over n terms, flattened: the leaves (start,
    length; each at most 128 terms) in order, and a postfix program over them (k >= 0:
    push leaf k's sum; -1: pop b, pop a, push a + b)."""
    los: list[int] = []
    lens: list[int] = []
    ops: list[int] = []

    def walk(lo: int, m: int) -> None:
        if m <= 128:
            ops.append(len(los))
            los.append(lo)
            lens.append(m)
            return
        m2 = m // 2
        m2 -= m2 % 8
        walk(lo, m2)
        walk(lo + m2, m - m2)
        ops.append(-1)

    walk(0, n)
    return np.array(los, np.int64), np.array(lens, np.int64), np.array(ops, np.int64)


def _combine(ops, la, lb, sa, sb):  # pragma: no cover - numba-compiled
    """Run a plan's postfix program on the leaf sums ``la``, ``lb`` (stacks ``sa``, ``sb``)."""
    top = 0
    for op in ops:
        if op >= 0:
            sa[top] = la[op]
            sb[top] = lb[op]
            top += 1
        else:
            top -= 1
            sa[top - 1] = sa[top - 1] + sa[top]
            sb[top - 1] = sb[top - 1] + sb[top]
    return sa[0], sb[0]


def _max_abs(x, r):  # pragma: no cover - numba-compiled
    """``max |x|`` (exact in any order; eight running maxima, ``r`` scratch of 8)."""
    n = x.shape[0]
    for j in range(8):
        r[j] = 0.0
    stop = n - n % 8
    for i in range(0, stop, 8):
        for j in range(8):
            a = abs(x[i + j])
            r[j] = a if a > r[j] else r[j]
    mx = 0.0
    for j in range(8):
        mx = r[j] if r[j] > mx else mx
    for i in range(stop, n):
        a = abs(x[i])
        mx = a if a > mx else mx
    return mx


def _loss_rows_kernel(u, target, leaf_lo, leaf_n, ops, out):  # pragma: no cover - numba
    """:func:`loss` of each row of ``u`` (P, T) against ``target`` (T,): the numpy
    code's operations on the same operands, each rounded on its own; the sums follow
    the plan of :func:`_pairwise_plan`."""
    n_p, n = u.shape
    k = leaf_lo.shape[0]
    la, lb = np.empty(k), np.empty(k)
    sa, sb = np.empty(k + 1), np.empty(k + 1)
    r = np.empty(8)  # scratch of _max_abs
    for j in range(k):
        la[j], lb[j] = _leaf_sum_absdiff(target, target, leaf_lo[j], leaf_n[j])
    m_t = (0.0 + _combine(ops, la, lb, sa, sb)[0]) / n
    dt = target - m_t
    for j in range(k):
        la[j], lb[j] = _leaf_sq_cov(target, m_t, dt, leaf_lo[j], leaf_n[j])
    st = np.sqrt((0.0 + _combine(ops, la, lb, sa, sb)[0]) / n)
    flat_t = st <= _REL_FLAT * max(1.0, _max_abs(target, r))
    for p in range(n_p):
        row = u[p]
        for j in range(k):
            la[j], lb[j] = _leaf_sum_absdiff(row, target, leaf_lo[j], leaf_n[j])
        s_u, s_err = _combine(ops, la, lb, sa, sb)
        m_u = (0.0 + s_u) / n
        for j in range(k):
            la[j], lb[j] = _leaf_sq_cov(row, m_u, dt, leaf_lo[j], leaf_n[j])
        s_sq, s_cov = _combine(ops, la, lb, sa, sb)
        su = np.sqrt((0.0 + s_sq) / n)
        cov = (0.0 + s_cov) / n
        flat_u = su <= _REL_FLAT * max(1.0, _max_abs(row, r))
        rho = 0.0
        if not (flat_u or flat_t):
            rho = cov / (su * st)
            if rho < -1.0:
                rho = -1.0
            elif rho > 1.0:
                rho = 1.0
        out[p] = (0.0 + s_err) / n + (1.0 - rho)


_loss_rows = None
_plans: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _plan(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    plan = _plans.get(n)
    if plan is None:
        plan = _plans[n] = _pairwise_plan(n)
    return plan


def _compiled_loss_rows():
    """The compiled row loss, or None without numba (then :func:`loss` itself)."""
    global _loss_rows
    if _loss_rows is None:
        try:
            import numba
        except ImportError:  # pragma: no cover - exercised where numba is absent
            _loss_rows = False
        else:
            jit = numba.njit(cache=True, nogil=True)
            g = globals()
            for name in ("_leaf_sum_absdiff", "_leaf_sq_cov", "_combine", "_max_abs"):
                g[name] = jit(g[name])  # the kernel resolves its callees by name
            _loss_rows = jit(_loss_rows_kernel)
    return _loss_rows or None


def loss_rows(u: np.ndarray, target: np.ndarray) -> np.ndarray:
    """:func:`loss` of each row of ``u`` (P, T) against one ``target`` (T,): the same
    values bit for bit, compiled where numba is installed (the training loop's loss)."""
    u, target = np.asarray(u), np.asarray(target)
    kernel = _compiled_loss_rows()
    if (kernel is None or u.ndim != 2 or target.ndim != 1 or u.shape[1] != target.shape[0]
            or u.shape[1] == 0 or u.dtype != np.float64 or target.dtype != np.float64):  # fmt: skip
        return loss(u, target)
    out = np.empty(u.shape[0])
    kernel(np.ascontiguousarray(u), np.ascontiguousarray(target), *_plan(u.shape[1]), out)
    return out
