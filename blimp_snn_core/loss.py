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
