"""Loss of paper eq. (5) on signals whose MAE and correlation are known."""

from __future__ import annotations

import numpy as np
import pytest

from blimp_snn_core.loss import loss, mae, pearson

T = np.sin(np.linspace(0, 6, 400))


def test_perfect_match_scores_zero():
    assert loss(T, T) == pytest.approx(0.0, abs=1e-12)


def test_offset_costs_its_mae_only():
    assert loss(T + 0.3, T) == pytest.approx(0.3)


def test_scaled_copy_keeps_full_correlation():
    assert pearson(2 * T, T) == pytest.approx(1.0)
    assert loss(2 * T, T) == pytest.approx(np.mean(np.abs(T)))


def test_inverted_signal_costs_two_plus_mae():
    assert loss(-T, T) == pytest.approx(2 * np.mean(np.abs(T)) + 2.0)


def test_constant_output_is_finite_and_uncorrelated():
    u = np.full_like(T, 0.1)
    assert pearson(u, T) == 0.0
    assert loss(u, T) == pytest.approx(np.mean(np.abs(u - T)) + 1.0)
    assert np.isfinite(loss(np.zeros(10), np.zeros(10)))
    assert loss(np.zeros(10), np.zeros(10)) == pytest.approx(1.0)


def test_batched_over_population_and_sequences():
    target = np.stack([T, -T])  # (B, T)
    u = np.stack([target, target + 1.0, -target])  # (P, B, T)
    out = loss(u, target)
    assert out.shape == (3, 2)
    np.testing.assert_allclose(out[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(out[1], 1.0)
    np.testing.assert_allclose(mae(u, target)[2], 2 * np.mean(np.abs(T)))
