"""The designed PD-LIF start (training/design.py): a spiking PD within the paper's
architecture and bounds, whose held map follows Kp e and whose triangles show Kd."""

from __future__ import annotations

import numpy as np
import pytest

from blimp_snn_core import behaviour as bh
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import REFERENCE_GAINS
from blimp_snn_core.training.design import D_LEVELS_M, P_LEVELS_M, designed_pd

KP, KD = REFERENCE_GAINS.kp, REFERENCE_GAINS.kd


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    path = tmp_path_factory.mktemp("design") / "pd.json"
    designed_pd().save(path)
    return bh.inspect_file(path)


def test_the_designed_net_is_a_valid_pd_lif_pair_file(tmp_path):
    cf = designed_pd()
    spec = cf.spec
    assert (cf.net, spec.hidden, spec.connectivity, spec.n_hid) == ("pd", "lif", "pair", 40)
    assert np.all(cf.values >= cf.spec.low) and np.all(cf.values <= cf.spec.high)
    back = ControllerFile.load(cf.save(tmp_path / "pd.json"))
    assert np.array_equal(back.values, cf.values)


def test_held_map_follows_kp_e_with_the_sign_of_every_error(report):
    assert report.passed
    for p in report.held:
        if 0.05 <= abs(p.error_m) <= 1.0:
            assert p.output_v == pytest.approx(KP * p.error_m, abs=0.1 + 0.06 * KP * abs(p.error_m))
    assert report.held_output(0.0, 30.0) == 0.0


def test_triangles_show_most_of_kd_and_the_pulse_leaves_nothing(report):
    kd = [p.kd_v_s_m for p in report.derivative]
    assert min(kd) > 0.6 * KD and max(kd) < 1.1 * KD
    assert report.check("pd_damps").passed
    # The step down at the pulse's end is a D kick (the delayed copies stop ~1.3 s late);
    # from 5 s on nothing is left: no memory, a PD and not a latch.
    after = dict(zip(report.pulse.after_s, report.pulse.output_v, strict=True))
    assert after[0.5] < -1.0 and abs(after[5.0]) < 1e-3 and abs(after[20.0]) < 1e-9


def test_levels_that_do_not_fill_the_pairs_or_leave_the_bounds_are_refused():
    with pytest.raises(ConfigError, match="encoder pairs"):
        designed_pd(p_levels=P_LEVELS_M[:-1])
    with pytest.raises(ConfigError, match="rise"):
        designed_pd(d_levels=tuple(reversed(D_LEVELS_M)))
    with pytest.raises(ConfigError, match="bounds"):
        designed_pd(d_scale=10.0)


def test_cli_writes_the_designed_file_and_refuses_a_gain_beyond_the_bounds(tmp_path, capsys):
    from blimp_snn_ros.cli import main

    out = tmp_path / "pd.json"
    assert main(["design", "--out", str(out)]) == 0
    assert np.array_equal(ControllerFile.load(out).values, designed_pd().values)
    assert main(["design", "--out", str(tmp_path / "x.json"), "--d-scale", "10"]) == 2
    assert "bounds" in capsys.readouterr().err and not (tmp_path / "x.json").exists()
