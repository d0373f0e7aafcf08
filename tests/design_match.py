"""A designed net against a stored copy of it, as exactly as the machine allows.

Every parameter must be equal bit for bit except the decoder weights: the design fits those
by least squares (``np.linalg.solve`` on BLAS products), and BLAS/LAPACK kernels are picked
per CPU and round differently in the last bits. Measured 2026-12-17: on an AMD EPYC (AVX2)
38 of the shipped integral net's 3,481 values, all decoder weights, came out 2e-15-1e-14 V
from the files made on an AVX-512 machine, and nothing else moved. A change of the design
itself (its levels, thresholds, weights, the fit) moves values by far more than 1e-12.
"""

from __future__ import annotations

import numpy as np

FITTED = frozenset({"dec_w"})
"""Blocks a least-squares fit computes (compared to 1e-12 relative, same signs)."""


def assert_same_design(got, want) -> None:
    """``got`` (a ControllerFile) is ``want``: the same spec, every block but the fitted
    ones bit for bit, the fitted ones within 1e-12 relative and with the same signs."""
    assert got.spec.to_dict() == want.spec.to_dict()
    g, w = got.spec.unflatten(got.values), want.spec.unflatten(want.values)
    assert set(g) == set(w)
    for name in w:
        if name in FITTED:
            np.testing.assert_allclose(g[name], w[name], rtol=1e-12, atol=0, err_msg=name)
            assert np.array_equal(np.sign(g[name]), np.sign(w[name])), name
        else:
            assert np.array_equal(g[name], w[name]), name
