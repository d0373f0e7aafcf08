"""Datasets: reproducible from their seed, targets per the reference controller, safe loading."""

from __future__ import annotations

import json

import numpy as np
import pytest

from blimp_snn_core import dataset as D
from blimp_snn_core.pid import REFERENCE_GAINS as G


@pytest.fixture(scope="module")
def pd_small():
    return D.build("pd", count=3, seed=11, recipe="paper")


@pytest.fixture(scope="module")
def i_small():
    return D.build("i", count=3, seed=11, recipe="paper")


def test_same_seed_same_data_other_seed_other_data(pd_small):
    again = D.build("pd", count=3, seed=11, recipe="paper")
    other = D.build("pd", count=3, seed=12, recipe="paper")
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


@pytest.fixture(scope="module")
def pd_behaviour():
    return D.build("pd", count=20, seed=3)


@pytest.fixture(scope="module")
def i_behaviour():
    return D.build("i", count=20, seed=3)


def test_behaviour_recipe_is_the_default_and_mixes_flights_and_held_errors(pd_behaviour):
    sources = [s.info["source"] for s in pd_behaviour.train]
    assert pd_behaviour.meta["recipe"] == "behaviour"
    assert sources.count("synthetic:pd-held-errors") == 12  # 60 %
    assert sources.count("sim:blimp-randomised") == 8
    assert len(set(sources[:8])) == 2  # interleaved: a prefix of the set holds both


def test_behaviour_pd_holds_errors_of_both_signs_up_to_a_metre(pd_behaviour):
    e = np.concatenate([s.error for s in pd_behaviour.train
                        if s.info["source"].startswith("synthetic")])  # fmt: skip
    for lo, hi in ((0.7, 1.1), (-1.1, -0.7), (0.05, 0.3), (-0.3, -0.05)):
        inside = (e > lo) & (e < hi)
        assert inside.mean() > 0.01, (lo, hi)
    # held: long runs of nearly constant error exist
    d = np.abs(np.diff(e)) < 0.05
    runs = np.diff(np.flatnonzero(np.concatenate([[True], ~d, [True]])))
    assert runs.max() > 100  # >= 10 s held


def test_behaviour_pd_flights_fly_randomised_blimps_with_one_metre_steps(pd_behaviour):
    flights = [s for s in pd_behaviour.train if s.info["source"] == "sim:blimp-randomised"]
    buoy = [s.info["net_buoyancy_g"] for s in flights]
    assert min(buoy) < -3 and max(buoy) > 0 and all(-10 <= b <= 5 for b in buoy)
    lists = [s for s in flights if s.info["schedule"] == "list"]
    for s in lists:
        assert sorted(set(s.info["levels_m"])) == [0.5, 1.5]


def test_behaviour_i_target_ramps_for_tens_of_seconds_and_reaches_the_clamp(i_behaviour):
    syn = [s for s in i_behaviour.train if s.info["source"].startswith("synthetic")]
    longest, clamped = 0, 0
    for s in syn:
        rising = np.abs(np.diff(s.target)) > 1e-4
        runs = np.diff(np.flatnonzero(np.concatenate([[True], ~rising, [True]])))
        longest = max(longest, runs.max())
        clamped += np.isclose(np.abs(s.target), G.i_clamp).any()
    assert longest * G.dt > 20  # the integral keeps moving for > 20 s at a stretch
    assert clamped >= 1
    assert min(s.error.min() for s in syn) < -0.3 and max(s.error.max() for s in syn) > 0.3


def test_unknown_recipe_is_refused():
    with pytest.raises(D.DatasetError.__mro__[1], match="recipe"):
        D.build("pd", count=1, recipe="magic")
