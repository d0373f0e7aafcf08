"""Population simulator on the CPU: a numba-compiled time loop, parallel over individuals.

Each (individual, sequence) pair runs as one independent job in a ``prange`` loop, with
its neuron state in thread-local arrays. The synaptic input is event-driven: only the
columns of neurons that spiked are added (spikes are binary), through a fan-out table
``targets[j, k]`` that lists the hidden neurons encoding neuron j feeds: its 2 pair
partners for pair connectivity, all hidden neurons for full connectivity. The operation
order matches :class:`blimp_snn_core.snn.SNN` term for term, so in float64 the spike
trains are identical (sums of weights may differ in the last bit, as BLAS orders them
differently).
"""

from __future__ import annotations

import numpy as np

from blimp_snn_core.spec import pair_blocks

try:
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None


def _require_numba() -> None:
    if numba is None:
        raise ImportError(
            "the numba backend needs numba: pip install numba (or use backend='torch')"
        )


def _kernel(
    enc_w, enc_b, enc_tau, enc_theta,
    targets, w_out,
    hid_tau_syn, hid_tau, hid_theta,
    has_rec, w_rec_t,
    has_th, tau_th, w_th_out, th_floor,
    dec_w, dec_tau,
    errors, out, rec_enc, rec_hid, record,
):  # fmt: skip
    """Run all jobs. Arrays are per individual (leading P axis); errors is (B, T)."""
    n_pop, n_enc = enc_w.shape
    n_hid = hid_tau.shape[1]
    n_fan = targets.shape[1]
    n_seq, n_t = errors.shape
    dt = enc_w.dtype
    for job in numba.prange(n_pop * n_seq):
        p = job // n_seq
        b = job - p * n_seq
        v_e = np.zeros(n_enc, dt)
        s_e = np.zeros(n_enc, np.bool_)
        i_h = np.zeros(n_hid, dt)
        v_h = np.zeros(n_hid, dt)
        s_h = np.zeros(n_hid, np.bool_)
        s_h_prev = np.zeros(n_hid, np.bool_)
        th = hid_theta[p].copy()
        th_in = np.zeros(n_hid, dt)
        zero = np.zeros(1, dt)[0]
        y = zero
        for t in range(n_t):
            e = errors[b, t]
            # Encoding layer (tau_syn = 0): v = tau v - s_{t-1} theta + (w e + b).
            for j in range(n_enc):
                v = enc_tau[p, j] * v_e[j]
                if s_e[j]:
                    v -= enc_theta[p, j]
                v += enc_w[p, j] * e + enc_b[p, j]
                v_e[j] = v
                s_e[j] = v > enc_theta[p, j]
            # Hidden synaptic current: decay, then recurrent (t-1) and feed-forward spikes.
            for i in range(n_hid):
                i_h[i] *= hid_tau_syn[p, i]
                s_h_prev[i] = s_h[i]
            if has_rec:
                for j in range(n_hid):
                    if s_h_prev[j]:
                        for i in range(n_hid):
                            i_h[i] += w_rec_t[p, j, i]
            if has_th:
                for i in range(n_hid):
                    th_in[i] = 0.0
            for j in range(n_enc):
                if s_e[j]:
                    for k in range(n_fan):
                        i_h[targets[j, k]] += w_out[p, j, k]
                    if has_th:
                        for i in range(n_hid):
                            th_in[i] += w_th_out[p, j, i]
            # Membrane with soft reset by the threshold crossed at t-1, then new threshold.
            acc = zero
            for i in range(n_hid):
                v = hid_tau[p, i] * v_h[i]
                if s_h_prev[i]:
                    v -= th[i]
                v += i_h[i]
                v_h[i] = v
                if has_th:
                    th[i] = (th[i] - hid_theta[p, i]) * tau_th[p, i] + hid_theta[p, i] + th_in[i]
                    if th[i] < th_floor[p]:
                        th[i] = th_floor[p]
                s = v > th[i]
                s_h[i] = s
                if s:
                    acc += dec_w[p, i]
            y = dec_tau[p] * y + acc
            out[p, b, t] = y
            if record:
                for j in range(n_enc):
                    rec_enc[p, b, t, j] = s_e[j]
                for i in range(n_hid):
                    rec_hid[p, b, t, i] = s_h[i]


_compiled = None


def _get_kernel():
    global _compiled
    _require_numba()
    if _compiled is None:
        _compiled = numba.njit(parallel=True, cache=True, nogil=True)(_kernel)
    return _compiled


def fan_out(d: dict[str, np.ndarray], connectivity: str) -> tuple[np.ndarray, np.ndarray]:
    """Fan-out table (n_enc, K) of hidden targets and the weights (P, n_enc, K) on them."""
    w_h = d["w_h"]  # (P, n_hid, n_enc)
    n_hid, n_enc = w_h.shape[-2:]
    if connectivity == "pair":
        targets = pair_blocks(n_enc)  # encoder j feeds the two hidden neurons of its block
    else:
        targets = np.broadcast_to(np.arange(n_hid), (n_enc, n_hid))
    cols = np.arange(n_enc)[:, None]
    w_out = w_h[:, targets, cols]  # w_out[p, j, k] = w_h[p, targets[j, k], j]
    return np.ascontiguousarray(targets, dtype=np.int64), w_out


def simulate(
    d: dict[str, np.ndarray],
    connectivity: str,
    recurrent: bool,
    adaptive: bool,
    errors: np.ndarray,
    *,
    dtype: type = np.float64,
    record: bool = False,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Run P networks (dense arrays with a leading P axis) on B error sequences of T steps.

    Returns the outputs (P, B, T) and, when ``record``, the encoding and hidden spike
    trains (P, B, T, n_enc) and (P, B, T, n_hid) as booleans.
    """
    kernel = _get_kernel()

    def c(a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=dtype)

    targets, w_out = fan_out(d, connectivity)
    n_pop, n_enc = d["enc_w"].shape
    n_hid = d["hid_tau"].shape[1]
    errors = c(np.atleast_2d(errors))
    n_seq, n_t = errors.shape
    out = np.empty((n_pop, n_seq, n_t), dtype=dtype)
    shp_e = (n_pop, n_seq, n_t, n_enc) if record else (1, 1, 1, 1)
    shp_h = (n_pop, n_seq, n_t, n_hid) if record else (1, 1, 1, 1)
    rec_enc, rec_hid = np.zeros(shp_e, np.bool_), np.zeros(shp_h, np.bool_)
    empty3 = np.zeros((n_pop, 1, 1), dtype=dtype)
    w_rec_t = c(np.swapaxes(d["w_rec"], 1, 2)) if recurrent else empty3
    w_th_out = c(np.swapaxes(d["w_th"], 1, 2)) if adaptive else empty3
    kernel(
        c(d["enc_w"]), c(d["enc_b"]), c(d["enc_tau"]), c(d["enc_theta"]),
        targets, c(w_out),
        c(d["hid_tau_syn"]), c(d["hid_tau"]), c(d["hid_theta"]),
        recurrent, w_rec_t,
        adaptive, c(d["tau_th"]), w_th_out, c(d["th_floor"]),
        c(d["dec_w"]), c(d["dec_tau"]),
        errors, out, rec_enc, rec_hid, record,
    )  # fmt: skip
    if record:
        return out, rec_enc, rec_hid
    return out, None, None
