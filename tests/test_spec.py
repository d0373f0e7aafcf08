"""The parameter table: sizes, bounds, flat <-> named, genes, dense expansion."""

from __future__ import annotations

import numpy as np
import pytest

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.spec import NetSpec, dense


@pytest.mark.parametrize(
    ("hidden", "connectivity", "size"),
    [
        # enc: 20 + 20 + 40 + 40; hid: w + 3*40; dec: 40 + 1
        ("lif", "pair", 120 + 80 + 120 + 41),
        ("lif", "full", 120 + 1600 + 120 + 41),
        ("iwta", "pair", 120 + 80 + 120 + 40 + 1600 + 41),
        ("rlif", "pair", 120 + 80 + 120 + 1600 + 41),
        ("riwta", "full", 120 + 1600 + 120 + 1600 + 40 + 1600 + 41),
    ],
)
def test_gene_count_follows_the_paper_table(hidden, connectivity, size):
    assert NetSpec(hidden, connectivity).size == size


def test_flatten_unflatten_round_trip_with_batch_dims():
    spec = NetSpec("riwta", "pair")
    x = spec.random(np.random.default_rng(0), 3)
    named = spec.unflatten(x)
    assert named["hid_w_th"].shape == (3, 40, 40)
    assert named["hid_w"].shape == (3, 40, 2)
    np.testing.assert_array_equal(spec.flatten(named), x)


def test_genes_map_unit_cube_onto_bounds():
    spec = NetSpec.for_net("pd", "lif")
    np.testing.assert_array_equal(spec.from_genes(np.zeros(spec.size)), spec.low)
    np.testing.assert_array_equal(spec.from_genes(np.ones(spec.size)), spec.high)
    x = spec.random(np.random.default_rng(1))
    np.testing.assert_allclose(spec.from_genes(spec.to_genes(x)), x)
    named = spec.unflatten(spec.high)
    assert named["enc_theta"].max() == 10.0 and named["enc_w"].max() == 2.0
    assert named["hid_tau_mem"].max() == 1.0 and named["dec_w"].max() == 1.0


def test_integral_net_bounds_decoder_decay_to_fast_leak():
    spec = NetSpec.for_net("i", "iwta")
    b = spec.block("dec_tau_mem")
    assert (b.low, b.high) == (0.0, 0.3)
    assert NetSpec.for_net("pd", "iwta").block("dec_tau_mem").high == 1.0


def test_lif_has_no_recurrent_or_threshold_parameters():
    assert "hid_w_rec" not in NetSpec("lif").names
    assert "hid_w_th" not in NetSpec("rlif").names
    assert "hid_w_rec" not in NetSpec("iwta").names


def test_dense_pair_connectivity_is_block_diagonal():
    spec = NetSpec("lif", "pair", 4, 4)
    p = spec.unflatten(spec.random(np.random.default_rng(2)))
    w = dense(spec, p)["w_h"]
    hw = p["hid_w"]
    expected = np.zeros((4, 4))
    expected[0, :2], expected[1, :2] = hw[0], hw[1]
    expected[2, 2:], expected[3, 2:] = hw[2], hw[3]
    np.testing.assert_array_equal(w, expected)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"hidden": "gru"}, "hidden"),
        ({"connectivity": "sparse"}, "connectivity"),
        ({"n_enc": 3, "n_hid": 3}, "n_enc"),
        ({"n_enc": 40, "n_hid": 20}, "n_hid"),
        ({"bounds": {"enc_w": (1.0, -1.0)}}, "bounds.enc_w"),
        ({"bounds": {"nonsense": (0.0, 1.0)}}, "bounds.nonsense"),
    ],
)
def test_invalid_spec_names_the_field(kwargs, field):
    with pytest.raises(ConfigError) as exc:
        NetSpec(**kwargs)
    assert exc.value.field == field
