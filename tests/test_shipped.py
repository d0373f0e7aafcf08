"""The trained nets shipped in params/: loadable, with provenance, and the defaults fly."""

from __future__ import annotations

import itertools

import pytest

from blimp_snn_core.controllers import DEFAULT_I_FILE, DEFAULT_PD_FILE, build_controller
from blimp_snn_core.evaluation import fly, summary_row
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.plants import load_blimp_params
from blimp_snn_core.resources import params_dir
from blimp_snn_core.spec import HIDDEN_TYPES

SHIPPED = [f"snn_{n}_{h}.json" for n, h in itertools.product(("pd", "i"), HIDDEN_TYPES)]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_net_loads_with_provenance(name):
    cf = ControllerFile.load(params_dir() / name)
    net, hidden = name[4:-5].split("_")
    assert (cf.net, cf.spec.hidden, cf.spec.connectivity) == (net, hidden, "pair")
    p = cf.provenance
    assert p["generations"] >= 10000 and p["seed"] in (0, 1, 2)
    assert 0 < p["test_loss"] < 2 and p["dataset"]["count"] == 100


def test_defaults_are_the_pair_chosen_in_docs_training():
    # R-IWTA-LIF PD + IWTA-LIF integral flew best of the 16 pairs (docs/training.md).
    assert (DEFAULT_PD_FILE, DEFAULT_I_FILE) == ("snn_pd_riwta.json", "snn_i_iwta.json")
    report = (params_dir().parent / "docs" / "training.md").read_text()
    assert "Best pair by these runs: PD R-IWTA-LIF, integral IWTA-LIF." in report


@pytest.mark.parametrize("mode", ["snn_pd", "pd_snn_i", "snn_full"])
def test_snn_modes_build_from_the_shipped_defaults(mode):
    ctl = build_controller(mode)
    ctl.step(0.3)
    assert ctl.terms


def test_shipped_snn_full_holds_the_negatively_buoyant_blimp():
    """docs/training.md's figures, seed 0 (measured 5.9 cm and 22.2 cm), with margin."""
    row = summary_row(fly(build_controller("snn_full"), load_blimp_params(buoyancy="negative"), 0))
    assert row["steps_ss_error_m"] < 0.15
    assert max(row["up_overshoot_m"], row["down_overshoot_m"]) < 0.40
