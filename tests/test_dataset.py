"""Datasets: reproducible from their seed, targets per the reference controller, safe loading."""

from __future__ import annotations

import json

import numpy as np
import pytest

from blimp_snn_core import dataset as D
from blimp_snn_core.pid import REFERENCE_GAINS as G


@pytest.fixture(scope="module")
def pd_small():
    return D.build("pd", count=3, seed=11)


@pytest.fixture(scope="module")
def i_small():
    return D.build("i", count=3, seed=11)


def test_same_seed_same_data_other_seed_other_data(pd_small):
    again = D.build("pd", count=3, seed=11)
    other = D.build("pd", count=3, seed=12)
    for a, b in zip(pd_small.train + pd_small.test, again.train + again.test, strict=True):
        np.testing.assert_array_equal(a.error, b.error)
        np.testing.assert_array_equal(a.target, b.target)
    assert not np.array_equal(pd_small.train[0].error, other.train[0].error)


def test_sizes_follow_the_paper(pd_small, i_small):
    assert [s.error.size for s in pd_small.train] == [1150] * 3  # 115 s files
    assert pd_small.test[0].error.size == 5000  # 500 s test set
    assert [s.error.size for s in i_small.train] == [2500] * 3  # 5 steps x 50 s
    assert len(i_small.train[0].info["bias_v"]) == 5


def test_test_set_is_not_a_training_set(pd_small):
    test = pd_small.test[0].error
    for s in pd_small.train:
        assert not np.array_equal(s.error, test[: s.error.size])


def test_pd_target_is_kp_e_plus_two_sample_derivative_saturated(pd_small):
    e = pd_small.train[0].error
    past2 = np.concatenate([[e[0], e[0]], e[:-2]])
    expected = np.clip(G.kp * e + G.kd * (e - past2) / (2 * G.dt), -3.3, 3.3)
    np.testing.assert_allclose(pd_small.train[0].target, expected, atol=1e-12)


def test_i_target_is_clamped_integral_of_the_error(i_small):
    e = i_small.train[1].error
    acc, expected = 0.0, []
    for x in e:
        acc = min(max(acc + G.ki * G.dt * x, -G.i_clamp), G.i_clamp)
        expected.append(acc)
    np.testing.assert_allclose(i_small.train[1].target, expected, atol=1e-12)


def test_i_flights_hold_each_setpoint_against_the_bias(i_small):
    # The PID's integral cancels the bias, so the error settles near zero in every step.
    e = i_small.train[0].error.reshape(5, 500)
    assert np.all(np.abs(e[:, -50:]).mean(axis=1) < 0.02)
    assert np.all(np.abs(e[:, :20]).max(axis=1) > 0.05)  # and each step starts with an error


def test_pd_flights_have_steps_and_varied_gains(pd_small):
    gains = [s.info["gains_v"]["kp"] for s in pd_small.train]
    assert len(set(gains)) == 3
    assert all(0.6 * G.kp <= k <= 1.4 * G.kp for k in gains)
    assert all(np.abs(s.error).max() > 0.2 for s in pd_small.train)


def test_round_trip_on_disk(tmp_path, pd_small):
    pd_small.save(tmp_path / "ds")
    back = D.Dataset.load(tmp_path / "ds")
    assert back.kind == "pd" and back.dt == 0.1 and back.meta["seed"] == 11
    np.testing.assert_array_equal(back.train[2].target, pd_small.train[2].target)
    assert back.train[2].info == pd_small.train[2].info


def test_from_errors_accepts_any_error_signal():
    e = np.sin(np.linspace(0, 10, 300)) * 0.3
    (seq,) = D.from_errors("pd", [e], [{"source": "flight.mcap"}])
    np.testing.assert_array_equal(seq.target, D.targets("pd", e))
    assert seq.info["source"] == "flight.mcap"


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        (lambda d: (d / "meta.json").unlink(), r"meta.json: not found"),
        (lambda d: (d / "meta.json").write_text("{"), r"meta.json: cannot read"),
        (lambda d: (d / "meta.json").write_text('{"format": "x"}'), r"meta.json: format"),
        (lambda d: (d / "train.npz").unlink(), r"train.npz: not found"),
        (lambda d: (d / "test.npz").write_bytes(b"garbage"), r"test.npz: cannot read"),
    ],
)
def test_bad_dataset_folder_names_the_file(tmp_path, pd_small, damage, match):
    folder = pd_small.save(tmp_path / "ds")
    damage(folder)
    with pytest.raises(D.DatasetError, match=match):
        D.Dataset.load(folder)


def test_nan_in_dataset_is_refused(tmp_path, pd_small):
    folder = pd_small.save(tmp_path / "ds")
    arrays = dict(np.load(folder / "train.npz"))
    arrays["error_001"][10] = np.nan
    np.savez(folder / "train.npz", **arrays)
    with pytest.raises(D.DatasetError, match=r"error_001: contains non-finite"):
        D.Dataset.load(folder)


def test_missing_sequence_is_refused(tmp_path, pd_small):
    folder = pd_small.save(tmp_path / "ds")
    meta = json.loads((folder / "meta.json").read_text())
    meta["train"].append({})
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(D.DatasetError, match=r"error_003: missing"):
        D.Dataset.load(folder)
