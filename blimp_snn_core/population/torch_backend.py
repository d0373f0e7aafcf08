"""Population simulator in torch: device-agnostic, vectorised over individuals and sequences.

The time loop is Python; each tick is a handful of batched tensor operations on
(P, B, N) states, so on a GPU the whole population advances in one kernel per
operation. Operation order follows :class:`blimp_snn_core.snn.SNN`.
"""

from __future__ import annotations

import numpy as np

try:
    import torch
except ImportError:  # pragma: no cover - exercised where torch is absent
    torch = None


def _require_torch() -> None:
    if torch is None:
        raise ImportError("the torch backend needs torch: pip install torch (or use 'numba')")


def to_tensors(d: dict[str, np.ndarray], dtype, device) -> dict[str, torch.Tensor]:
    """Dense numpy arrays -> tensors on ``device`` with ``dtype``."""
    return {k: torch.as_tensor(np.asarray(v), dtype=dtype, device=device) for k, v in d.items()}


def run(
    t: dict[str, torch.Tensor],
    errors: torch.Tensor,
    recurrent: bool,
    adaptive: bool,
    record: bool = False,
):
    """Advance P networks over B sequences; ``t`` holds dense tensors with a leading P axis.

    Returns outputs (P, B, T) and, when ``record``, spike trains (P, B, T, N) as bool.
    """
    n_pop, n_enc = t["enc_w"].shape
    n_hid = t["hid_tau"].shape[1]
    n_seq, n_t = errors.shape
    kw = {"dtype": errors.dtype, "device": errors.device}
    # Broadcast parameters to (P, 1, N) once.
    enc_w, enc_b = t["enc_w"][:, None], t["enc_b"][:, None]
    enc_tau, enc_theta = t["enc_tau"][:, None], t["enc_theta"][:, None]
    tau_syn, tau_mem = t["hid_tau_syn"][:, None], t["hid_tau"][:, None]
    theta = t["hid_theta"][:, None]
    w_h_t = t["w_h"].transpose(1, 2)  # (P, n_enc, n_hid): s (P,B,n_enc) @ -> (P,B,n_hid)
    w_rec_t = t["w_rec"].transpose(1, 2) if recurrent else None
    w_th_t = t["w_th"].transpose(1, 2) if adaptive else None
    tau_th = t["tau_th"][:, None]
    th_floor = t["th_floor"][:, None, None]
    dec_w, dec_tau = t["dec_w"][:, None], t["dec_tau"][:, None]

    v_e = torch.zeros(n_pop, n_seq, n_enc, **kw)
    s_e = torch.zeros_like(v_e)
    i_h = torch.zeros(n_pop, n_seq, n_hid, **kw)
    v_h, s_h = torch.zeros_like(i_h), torch.zeros_like(i_h)
    th = theta.expand(n_pop, n_seq, n_hid).clone()
    y = torch.zeros(n_pop, n_seq, **kw)
    out = torch.empty(n_pop, n_seq, n_t, **kw)
    bkw = {"dtype": torch.bool, "device": errors.device}
    rec_e = torch.zeros(n_pop, n_seq, n_t, n_enc, **bkw) if record else None
    rec_h = torch.zeros(n_pop, n_seq, n_t, n_hid, **bkw) if record else None
    for k in range(n_t):
        e = errors[None, :, k, None]  # (1, B, 1)
        v_e = enc_tau * v_e - s_e * enc_theta + (enc_w * e + enc_b)
        s_e = (v_e > enc_theta).to(v_e.dtype)
        i_h = tau_syn * i_h
        if w_rec_t is not None:
            i_h = i_h + torch.bmm(s_h, w_rec_t)
        i_h = i_h + torch.bmm(s_e, w_h_t)
        v_h = tau_mem * v_h - s_h * th + i_h
        if w_th_t is not None:
            th = (th - theta) * tau_th + theta + torch.bmm(s_e, w_th_t)
            th = torch.maximum(th, th_floor)
        s_h = (v_h > th).to(v_h.dtype)
        y = dec_tau * y + (s_h * dec_w).sum(-1)
        out[:, :, k] = y
        if record:
            rec_e[:, :, k] = s_e.bool()
            rec_h[:, :, k] = s_h.bool()
    return out, rec_e, rec_h


def run_per_individual(
    t: dict[str, torch.Tensor], errors: torch.Tensor, recurrent: bool, adaptive: bool
):
    """Naive baseline: one individual at a time, the way SNN libraries are usually driven."""
    outs = []
    for p in range(t["enc_w"].shape[0]):
        one = {k: v[p : p + 1] for k, v in t.items()}
        outs.append(run(one, errors, recurrent, adaptive)[0])
    return torch.cat(outs, dim=0)


def simulate(
    d: dict[str, np.ndarray],
    recurrent: bool,
    adaptive: bool,
    errors: np.ndarray,
    *,
    dtype=None,
    device: str | None = None,
    record: bool = False,
    naive: bool = False,
):
    """numpy in, numpy out wrapper around :func:`run` (``naive`` uses the per-individual loop)."""
    _require_torch()
    tdtype = {np.float32: torch.float32, np.float64: torch.float64, None: torch.float64}.get(
        dtype, dtype
    )
    dev = torch.device(device or "cpu")
    tens = to_tensors(d, tdtype, dev)
    err = torch.as_tensor(np.atleast_2d(errors), dtype=tdtype, device=dev)
    with torch.no_grad():
        if naive:
            return run_per_individual(tens, err, recurrent, adaptive).cpu().numpy(), None, None
        out, re, rh = run(tens, err, recurrent, adaptive, record)
    return out.cpu().numpy(), _numpy(re), _numpy(rh)


def _numpy(x):
    return None if x is None else x.cpu().numpy()
