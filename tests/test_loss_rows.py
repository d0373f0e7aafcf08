"""The compiled row loss the trainer uses equals :func:`loss` bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from blimp_snn_core.loss import _pairwise_plan, loss, loss_rows

LENGTHS = [*range(1, 140), 255, 256, 257, 1150, 1151, 2500, 5000, 8193, 20001]


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("n", LENGTHS)
def test_rows_equal_numpy_loss_bit_for_bit(n):
    rng = np.random.default_rng(n)
    t = rng.normal(size=n) * rng.uniform(0.01, 100)
    u = rng.normal(size=(6, n)) * rng.uniform(0.01, 100) + rng.normal()
    u[1] = 0.25  # flat output
    u[2] = t  # perfect
    u[3] = -t  # inverted
    u[4] = -0.0
    if n > 3:
        u[5, ::3] = np.nan
    assert _same(loss_rows(u, t), loss(u, t))
    flat = np.round(t, 0) * 0 + 1.5  # flat target
    assert _same(loss_rows(u, flat), loss(u, flat))


def test_other_shapes_fall_back_to_numpy():
    rng = np.random.default_rng(0)
    u, t = rng.normal(size=(3, 2, 50)), rng.normal(size=(2, 50))
    assert _same(loss_rows(u, t), loss(u, t))
    assert _same(loss_rows(u[0, 0], t[0]), loss(u[0, 0], t[0]))


def test_plan_covers_every_term_once_in_numpys_order():
    for n in (1, 7, 8, 128, 129, 1150, 5000):
        lo, ln, ops = _pairwise_plan(n)
        assert ln.max() <= 128 and lo[0] == 0 and lo[-1] + ln[-1] == n
        assert np.array_equal(lo[1:], (lo + ln)[:-1])
        assert (ops >= 0).sum() == len(lo) and (ops == -1).sum() == len(lo) - 1
