"""Batched population simulator for training: P parameter sets x B inputs x T steps.

Backends: ``"numba"`` (CPU default: compiled time loop, parallel over individuals) and
``"torch"`` (device-agnostic, for a GPU). Both agree with the numpy reference
:class:`blimp_snn_core.snn.SNN`: identical spike trains in float64. The backend modules
are imported lazily, so importing this package loads neither numba nor torch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from blimp_snn_core.spec import NetSpec, dense

BACKENDS: tuple[str, ...] = ("numba", "torch")


@dataclass
class PopulationResult:
    """Outputs (P, B, T) and, when recorded, spike trains (P, B, T, N) as booleans."""

    output: np.ndarray
    enc_spikes: np.ndarray | None = None
    hid_spikes: np.ndarray | None = None


def simulate(
    spec: NetSpec,
    values: np.ndarray,
    errors: np.ndarray,
    *,
    backend: str = "numba",
    dtype: type = np.float64,
    device: str | None = None,
    record: bool = False,
) -> PopulationResult:
    """Run a population of networks open loop over error sequences.

    ``values`` is (P, spec.size) parameter values (not genes); ``errors`` is (B, T) or
    (T,). Returns a :class:`PopulationResult`; outputs are in volts.
    """
    values = np.atleast_2d(np.asarray(values, dtype=np.float64))
    if values.shape[-1] != spec.size:
        raise ValueError(f"expected (P, {spec.size}) parameter values, got {values.shape}")
    if backend == "numba":  # reads the flat values itself: no dense (P, N, N) arrays
        from blimp_snn_core.population import numba_backend

        out = numba_backend.simulate(spec, values, errors, dtype=dtype, record=record)
    elif backend == "torch":
        from blimp_snn_core.population import torch_backend

        d = dense(spec, spec.unflatten(values))
        out = torch_backend.simulate(
            d, spec.recurrent, spec.adaptive, errors, dtype=dtype, device=device, record=record
        )
    else:
        raise ValueError(f"backend {backend!r} is not one of {BACKENDS}")
    return PopulationResult(*out)
