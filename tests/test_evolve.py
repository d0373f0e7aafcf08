"""Closed-loop evolution: warm start, improvement, exact resume, files that fly."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba")
pytest.importorskip("evotorch")

from blimp_snn_core.controllers import build_controller
from blimp_snn_core.dataset import build
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.loss import loss
from blimp_snn_core.metrics import TAKEOFF_CLEARANCE_M
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.population import simulate
from blimp_snn_core.spec import NetSpec
from blimp_snn_core.training.evolve import ClosedLoopTrainer, EvolveConfig


@pytest.fixture(scope="module")
def starts(tmp_path_factory):
    d = tmp_path_factory.mktemp("starts")
    rng = np.random.default_rng(0)
    files = {}
    for kind, hidden in (("pd", "lif"), ("i", "iwta")):
        spec = NetSpec.for_net(kind, hidden, n=6)
        files[kind] = str(ControllerFile(kind, spec, spec.random(rng)).save(d / f"{kind}.json"))
        files[f"{kind}_data"] = str(build(kind, count=2, seed=1).save(d / f"{kind}_data"))
    return files


def cfg(starts, **kw) -> EvolveConfig:
    base = dict(mode="snn_full", pd_file=starts["pd"], i_file=starts["i"], generations=6,
                popsize=6, blimps=2, flight_s=20.0, hold_s=(4.0, 8.0), test_flights=2,
                test_every=2, checkpoint_every=2, seed=4, pd_data=starts["pd_data"],
                i_data=starts["i_data"], imitation_weight=1.0, behaviour_weight=0.0)  # fmt: skip
    return EvolveConfig(**{**base, **kw})


def test_start_is_the_warm_start_and_the_genome_joins_both_nets(starts, tmp_path):
    tr = ClosedLoopTrainer(cfg(starts), tmp_path / "run")
    pd, i = ControllerFile.load(starts["pd"]), ControllerFile.load(starts["i"])
    assert tr.searcher.m.numel() == pd.spec.size + i.spec.size
    nets = tr.nets(tr.searcher.m.numpy())
    np.testing.assert_allclose(nets["pd"][1][0], pd.values, atol=1e-12)
    np.testing.assert_allclose(nets["i"][1][0], i.values, atol=1e-12)


def test_run_writes_both_nets_that_fly_and_record_their_origin(starts, tmp_path):
    from blimp_snn_core.training.fitness import evaluate

    tr = ClosedLoopTrainer(cfg(starts), tmp_path / "run")
    assert tr.run(progress=False)
    paths = tr.write_outputs()
    pd = ControllerFile.load(paths["snn_pd_lif.json"])
    i = ControllerFile.load(paths["snn_i_iwta.json"])
    assert pd.provenance["method"].startswith("closed-loop evolution")
    assert pd.provenance["start"]["file"] == starts["pd"]
    assert pd.provenance["fitness"]["takeoff_clearance_m"] == TAKEOFF_CLEARANCE_M  # the rule
    tested = [r["test_mean"] for r in tr.rows if r["test_mean"] != ""]
    assert pd.provenance["test_cost_m"] == tr.best_test <= min(tested)
    # the files hold the kept genome: flying them on the test set gives its test cost
    cost = evaluate("snn_full", tr.test_set, pd=(pd.spec, pd.values[None]),
                    i=(i.spec, i.values[None]))  # fmt: skip
    ident = sum(tr.cfg.imitation_weight * np.mean([loss(simulate(cf.spec, cf.values[None],
                s.error[None]).output[:, 0], s.target)[0] for s in tr.data[k].test])
                for k, cf in (("pd", pd), ("i", i)))  # fmt: skip
    assert cost[0] + ident == pytest.approx(tr.best_test, abs=1e-9)
    assert pd.provenance["test_loss"] == pytest.approx(
        float(np.mean([loss(simulate(pd.spec, pd.values[None], s.error[None]).output[:, 0],
                            s.target)[0] for s in tr.data["pd"].test])))  # fmt: skip
    ctl = build_controller("snn_full", pd_file=paths["snn_pd_lif.json"],
                           i_file=paths["snn_i_iwta.json"])  # fmt: skip
    assert set(ctl.terms) == {"snn_pd", "snn_i"}


def test_interrupted_then_resumed_equals_uninterrupted(starts, tmp_path):
    c = cfg(starts)
    straight = ClosedLoopTrainer(c, tmp_path / "straight")
    straight.run(progress=False)
    first = ClosedLoopTrainer(dataclasses.replace(c, generations=4), tmp_path / "resumed")
    first.run(progress=False)
    second = ClosedLoopTrainer(c, tmp_path / "resumed")
    second.resume()
    second.run(progress=False)
    np.testing.assert_array_equal(second.best_genes, straight.best_genes)
    np.testing.assert_array_equal(second.searcher.m.numpy(), straight.searcher.m.numpy())
    assert [r["train_best"] for r in second.rows] == [r["train_best"] for r in straight.rows]


def test_identity_term_keeps_the_nets_what_they_are(starts, tmp_path):
    """Weight 0 is closed loop only; with a weight the cost adds the imitation losses."""
    genes = None
    costs = {}
    for w in (0.0, 1.0):
        tr = ClosedLoopTrainer(cfg(starts, imitation_weight=w), tmp_path / f"w{w}")
        genes = tr.searcher.m.numpy()[None] if genes is None else genes
        costs[w] = tr.test_loss(genes)[0]
    nets = tr.nets(genes)
    ident = sum(np.mean([loss(simulate(*nets[k], s.error[None]).output[:, 0], s.target)[0]
                         for s in tr.data[k].test]) for k in ("pd", "i"))  # fmt: skip
    assert costs[1.0] - costs[0.0] == pytest.approx(ident, rel=1e-9)
    with pytest.raises(ConfigError, match="pd_data"):
        EvolveConfig(mode="snn_full", pd_file="a", i_file="b", i_data="x", imitation_weight=1.0)


def test_resume_refuses_other_start_nets(starts, tmp_path):
    ClosedLoopTrainer(cfg(starts, generations=2), tmp_path / "run").run(progress=False)
    other = cfg(starts, pd_file=starts["pd"], i_file=starts["pd"].replace("pd.json", "i.json"))
    tr = ClosedLoopTrainer(dataclasses.replace(other, seed=5), tmp_path / "run")
    with pytest.raises(ConfigError, match="seed"):
        tr.resume()


def test_missing_start_net_and_wrong_kind_are_config_errors(starts, tmp_path):
    with pytest.raises(ConfigError, match="i_file"):
        EvolveConfig(mode="snn_full", pd_file=starts["pd"], imitation_weight=0.0)
    with pytest.raises(ConfigError, match="'i' slot"):
        ClosedLoopTrainer(cfg(starts, i_file=starts["pd"]), tmp_path / "run")


def test_cli_runs_a_tiny_evolution_and_refuses_a_missing_start(starts, tmp_path, capsys):
    from blimp_snn_ros.cli import main

    base = ["evolve", "--pd-file", starts["pd"], "--generations", "2", "--popsize", "6",
            "--blimps", "1", "--flight-s", "20", "--hold-s", "4", "8", "--test-flights", "1",
            "--test-every", "1", "--quiet", "--out", str(tmp_path / "cli")]  # fmt: skip
    assert main(base + ["--imitation-weight", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "i_file" in err[0]
    free = base + ["--i-file", starts["i"], "--imitation-weight", "0", "--out",
                   str(tmp_path / "free")]  # fmt: skip
    assert main(free) == 0  # closed loop only: no imitation loss to record (None, not NaN)
    prov = ControllerFile.load(tmp_path / "free" / "snn_pd_lif.json").provenance
    assert prov["test_loss"] is None
    ok = base + ["--i-file", starts["i"], "--pd-data", starts["pd_data"],
                 "--i-data", starts["i_data"]]  # fmt: skip
    assert main(ok) == 0
    assert ControllerFile.load(tmp_path / "cli" / "snn_i_iwta.json").net == "i"


def test_a_frozen_net_flies_unchanged_and_only_the_other_evolves(starts, tmp_path):
    tr = ClosedLoopTrainer(cfg(starts, frozen=("i",), generations=2), tmp_path / "run")
    pd0, i0 = ControllerFile.load(starts["pd"]), ControllerFile.load(starts["i"])
    assert tr.searcher.m.numel() == pd0.spec.size
    assert set(tr.data) == {"pd"}
    tr.run(progress=False)
    paths = tr.write_outputs()
    i = ControllerFile.load(paths["snn_i_iwta.json"])
    np.testing.assert_array_equal(i.values, i0.values)
    assert i.provenance == i0.provenance
    pd = ControllerFile.load(paths["snn_pd_lif.json"])
    assert pd.provenance["frozen"] == {"i": starts["i"]}
    with pytest.raises(ConfigError, match="frozen"):
        EvolveConfig(mode="snn_full", pd_file="a", i_file="b", frozen=("pd", "i"),
                     imitation_weight=0.0)  # fmt: skip


def test_frozen_blocks_keep_their_start_values_and_the_rest_evolves(starts, tmp_path):
    from blimp_snn_core.training.evolve import INTEGRATOR_BLOCKS, free_mask

    i0 = ControllerFile.load(starts["i"])
    kw = dict(frozen_blocks=INTEGRATOR_BLOCKS, generations=2, imitation_weight=0.0,
              behaviour_weight=0.1)  # fmt: skip
    tr = ClosedLoopTrainer(cfg(starts, **kw), tmp_path / "run")
    free = free_mask(i0.spec, "i", INTEGRATOR_BLOCKS)
    kept = {b.name for b in i0.spec.blocks if not free[b.start]}
    assert kept == {"enc_w", "enc_b", "enc_tau_mem", "enc_theta", "hid_w", "hid_tau_syn",
                    "hid_tau_th", "hid_w_th"}  # fmt: skip
    pd0 = ControllerFile.load(starts["pd"])
    assert tr.searcher.m.numel() == pd0.spec.size + int(free.sum())
    np.testing.assert_allclose(tr.nets(tr.searcher.m.numpy())["i"][1][0], i0.values, atol=1e-12)
    tr.run(progress=False)
    i = ControllerFile.load(tr.write_outputs()["snn_i_iwta.json"])
    np.testing.assert_array_equal(i.values[~free], i0.values[~free])  # bit for bit
    assert not np.allclose(i.values[free], i0.values[free])  # the readout did evolve
    assert i.provenance["frozen_blocks"] == list(INTEGRATOR_BLOCKS)
    assert "frozen_blocks" in tr.identity()
    assert "frozen_blocks" not in ClosedLoopTrainer(cfg(starts), tmp_path / "b").identity()
    for bad in (("x:enc_*",), ("i",), ("i:*",)):
        with pytest.raises(ConfigError, match="frozen_blocks"):
            ClosedLoopTrainer(cfg(starts, frozen_blocks=bad), tmp_path / "c")


def test_cli_freeze_blocks_names_patterns_or_the_integrator():
    from blimp_snn_core.training.commands import _blocks
    from blimp_snn_core.training.evolve import INTEGRATOR_BLOCKS

    assert _blocks("") == ()
    assert _blocks("integrator") == INTEGRATOR_BLOCKS
    assert _blocks("i:enc_*, pd:dec_w") == ("i:enc_*", "pd:dec_w")


@pytest.mark.parametrize("bad", [-0.1, 1.5])
def test_takeoff_fraction_outside_0_1_is_a_config_error(starts, bad):
    with pytest.raises(ConfigError, match="takeoff"):
        cfg(starts, takeoff=bad)


def test_held_flights_are_flown_recorded_and_part_of_the_runs_identity(starts, tmp_path):
    from blimp_snn_core.training.fitness import HELD_G, HELD_RANGE_S

    held = cfg(starts, held=0.5, flight_s=150.0, generations=2, test_every=2)
    tr = ClosedLoopTrainer(held, tmp_path / "held")
    pushed = (tr.test_set.force_n < tr.test_set.force_n[:, -1:] - 1e-12).any(axis=1)
    assert pushed.sum() == 1  # ceil(0.5 * 2) of the test flights, and each generation's too
    assert tr.identity()["held"] == 0.5
    assert tr.run(progress=False)
    pd = ControllerFile.load(tr.write_outputs()["snn_pd_lif.json"])
    fit = pd.provenance["fitness"]
    assert (fit["held"], fit["held_range_s"], fit["held_g"]) == (0.5, list(HELD_RANGE_S), HELD_G)
    plain = ClosedLoopTrainer(cfg(starts, flight_s=150.0), tmp_path / "plain")
    assert "held" not in plain.identity()  # runs from before it resume as they were


@pytest.mark.parametrize("bad", [dict(held=-0.1), dict(held=1.5), dict(held=0.25)])
def test_a_held_fraction_outside_0_1_or_flights_too_short_for_it_are_refused(starts, bad):
    with pytest.raises(ConfigError, match="held"):
        cfg(starts, **bad)  # (flight_s 20 s: too short for holds of up to 120 s)


def test_a_wider_buoyancy_range_draws_heavier_blimps_and_is_part_of_the_identity(
        starts, tmp_path):  # fmt: skip
    wide = ClosedLoopTrainer(cfg(starts, buoyancy_g=(-15.0, -12.0), test_flights=4),
                             tmp_path / "wide")  # fmt: skip
    from blimp_snn_core.plants.params import GRAM_FORCE_N

    g = wide.test_set.force_n[:, 0] / GRAM_FORCE_N  # net buoyancy: no held flights here
    assert np.all((g >= -15.0 - 1e-9) & (g <= -12.0 + 1e-9))
    wide.next_case()
    g = wide._flights.force_n[:, 0] / GRAM_FORCE_N
    assert np.all((g >= -15.0 - 1e-9) & (g <= -12.0 + 1e-9))
    assert wide.identity()["buoyancy_g"] == [-15.0, -12.0]
    assert wide.run(progress=False)
    pd = ControllerFile.load(wide.write_outputs()["snn_pd_lif.json"])
    assert pd.provenance["fitness"]["ranges"]["buoyancy_g"] == [-15.0, -12.0]
    plain = ClosedLoopTrainer(cfg(starts), tmp_path / "plain")
    assert "buoyancy_g" not in plain.identity()  # runs from before it resume as they were


@pytest.mark.parametrize("bad", [(-5.0, -10.0), (float("nan"), 1.0), (-1000.0, 0.0)])
def test_a_buoyancy_range_that_is_empty_non_finite_or_absurd_is_refused(starts, bad):
    with pytest.raises(ConfigError, match="buoyancy_g"):
        cfg(starts, buoyancy_g=bad)


def test_a_step_range_sets_the_flights_steps_and_is_part_of_the_identity(starts, tmp_path):
    big = ClosedLoopTrainer(cfg(starts, step_m=(1.2, 1.4), flight_s=60.0, test_flights=4),
                            tmp_path / "big")  # fmt: skip
    for flights in (big.test_set, (big.next_case(), big._flights)[1]):
        for ref in flights.reference:
            jumps = np.abs(np.diff(ref))
            sizes = jumps[jumps > 1e-9]
            assert sizes.size and np.all(sizes <= 1.4 + 1e-9)
            assert sizes.max() >= 1.2 - 1e-9  # (a step may be shrunk to fit 0.4-1.8 m)
    assert big.identity()["step_m"] == [1.2, 1.4]
    plain = ClosedLoopTrainer(cfg(starts), tmp_path / "plain")
    assert "step_m" not in plain.identity()
    for ref in plain.test_set.reference:  # the default: 0.3-1.0 m, as every run before it
        jumps = np.abs(np.diff(ref))
        assert np.all(jumps[jumps > 1e-9] <= 1.0 + 1e-9)


@pytest.mark.parametrize("bad", [(0.0, 1.0), (1.0, 0.5), (0.3, 1.5), (float("inf"), 1.0)])
def test_a_step_range_outside_the_height_range_is_refused(starts, bad):
    with pytest.raises(ConfigError, match="step_m"):
        cfg(starts, step_m=bad)


def test_an_extra_delay_range_sets_the_lidar_delays_and_is_part_of_the_identity(starts, tmp_path):
    from blimp_snn_core.plants.params import default_blimp_params

    shipped = default_blimp_params().lidar.delay_samples
    slow = ClosedLoopTrainer(cfg(starts, extra_delay=(3, 3), test_flights=3), tmp_path / "slow")
    plain = ClosedLoopTrainer(cfg(starts, test_flights=3), tmp_path / "plain")
    assert np.all(slow.test_set.plant_int[:, 1] == shipped + 3)  # (R, 2): substeps, delay
    assert np.all(plain.test_set.plant_int[:, 1] <= shipped + 1)
    assert slow.identity()["extra_delay"] == [3, 3]
    assert "extra_delay" not in plain.identity()


@pytest.mark.parametrize("bad", [(-1, 1), (2, 1), (0, 9), (0.5, 1)])
def test_an_extra_delay_range_that_is_negative_empty_or_fractional_is_refused(starts, bad):
    with pytest.raises(ConfigError, match="extra_delay"):
        cfg(starts, extra_delay=bad)


def test_the_evolve_commands_range_defaults_are_the_fitness_defaults():
    """The CLI writes them as literals (importing the fitness would slow every command's
    start); they must stay those of ``BlimpRanges`` and ``STEP_RANGE_M``."""
    import argparse

    from blimp_snn_core.training.commands import add_evolve
    from blimp_snn_core.training.fitness import STEP_RANGE_M, BlimpRanges

    p = argparse.ArgumentParser()
    add_evolve(p)
    a = p.parse_args(["--out", "x", "--i-file", "i.json"])
    assert tuple(a.buoyancy_g) == BlimpRanges.buoyancy_g
    assert tuple(a.extra_delay) == BlimpRanges.extra_delay
    assert tuple(a.step_m) == STEP_RANGE_M
    assert a.pd_odd == 0.0


def test_pd_odd_without_an_evolved_pd_net_is_refused(starts):
    with pytest.raises(ConfigError, match="pd_odd"):
        cfg(starts, pd_odd=1.0, behaviour_weight=1.0, frozen=("pd",))
    with pytest.raises(ConfigError, match="pd_odd"):
        cfg(starts, mode="pd_snn_i", pd_file="", pd_odd=1.0, behaviour_weight=1.0)


def test_the_odd_hinge_enters_the_training_cost_and_its_version_the_identity(starts, tmp_path):
    from blimp_snn_core.training import probes as P

    base = cfg(starts, imitation_weight=0.0, behaviour_weight=1.0)
    off = ClosedLoopTrainer(base, tmp_path / "off")
    on = ClosedLoopTrainer(dataclasses.replace(base, pd_odd=3.0), tmp_path / "on")
    genes = np.stack([on.searcher.m.numpy()] * 2)
    spec, values = on.nets(genes)["pd"]
    out = simulate(spec, values, P.probes("pd").errors).output
    odd = P.pd_odd_cost(out, P.probes("pd"))
    assert odd[0] > 0.0  # a random net is not odd
    np.testing.assert_allclose(on.test_loss(genes), off.test_loss(genes) + 3.0 * odd, atol=1e-12)
    assert on.identity()["pd_odd_version"] == P.PD_ODD_VERSION
    assert "pd_odd_version" not in off.identity()
