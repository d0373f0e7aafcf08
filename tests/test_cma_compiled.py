"""The compiled CMA-ES step (``FullCMAES.compiled``, ``TrainConfig.cma_step``): EvoTorch's
maths up to rounding, in every branch of its step; deterministic; resumable."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest
import torch
from evotorch import Problem
from test_training import drop_config_field, resumed_equals_straight

from blimp_snn_core import dataset as D
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.training.cmaes import FullCMAES, get_state, make_searcher, set_state
from blimp_snn_core.training.trainer import TrainConfig, Trainer

pytest.importorskip("numba")

STATE = ("m", "C", "A", "sigma", "p_sigma", "p_c")


def rosen(genes: np.ndarray) -> np.ndarray:
    """A curved valley: the covariance has to learn a shape, not just a scale."""
    x = 4 * genes - 2
    return np.sum(100 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1 - x[:, :-1]) ** 2, axis=1)


def searcher(dim: int, popsize: int, **cma: object) -> FullCMAES:
    """Our FullCMAES built directly (make_searcher does not pass EvoTorch's options)."""
    def evaluate(x: torch.Tensor) -> torch.Tensor:
        return torch.as_tensor(rosen(x.numpy()), dtype=x.dtype)

    problem = Problem("min", evaluate, solution_length=dim, vectorized=True,
                      initial_bounds=(0.0, 1.0), dtype=torch.float64, seed=11,
                      store_solution_stats=False)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return FullCMAES(problem, stdev_init=0.1, popsize=popsize,
                         center_init=np.full(dim, 0.3), **cma)  # fmt: skip


CASES = {
    "active": dict(active=True),
    "plain": dict(active=False),
    "csa squared": dict(active=True, csa_squared=True),
    "stalled h_sig": dict(active=True, stall=True),
    "c_m 0.5, odd popsize": dict(active=True, c_m=0.5, popsize=13),
    "plain, odd popsize": dict(active=False, popsize=13),
    "decomposed every 2nd": dict(active=True, popsize=6, dim=100),
}


@pytest.mark.parametrize("case", CASES)
def test_compiled_step_is_evotorchs_step_from_the_same_state_up_to_rounding(case, monkeypatch):
    """From the state EvoTorch's step reached, one compiled step and one EvoTorch step (the
    same normals: the generator state is copied too) give the same m, paths, sigma, C and
    A to 1e-14 relative, generation after generation, in each branch of the step: active
    and plain CMA, the squared step-size rule, a stalled rank-one path (h_sig = 0, forced
    by a long p_sigma), c_m != 1, an odd popsize (a zero middle weight), and a covariance
    factorised every other generation."""
    from blimp_snn_core.training import cmaes

    kw = dict(CASES[case])
    stall, dim, popsize = kw.pop("stall", False), kw.pop("dim", 24), kw.pop("popsize", 12)
    ref, ours = searcher(dim, popsize, **kw), searcher(dim, popsize, **kw)
    ours.compiled = True
    if case == "decomposed every 2nd":
        assert ref.decompose_C_freq == 2
    real, h_seen = cmaes._compiled_after_ranking(), []

    def spy(*args):
        out = real(*args)
        h_seen.append(out[1])
        return out

    monkeypatch.setattr(cmaes, "_compiled_after_ranking", lambda: spy)
    differs = False
    for gen in range(25):
        if gen > 0:  # (generation 0: both fresh from the same seed; the paths are 0.0)
            if stall:  # |p_sigma|^2 / d = 10, far above h_sig's 2 + 4 / (d + 1): h_sig = 0
                ref.p_sigma = ref.p_sigma * (10 * dim) ** 0.5 / torch.norm(ref.p_sigma)
            set_state(ours, get_state(ref))
        ref.step()
        ours.step()
        for k in STATE:
            a, b = getattr(ref, k), getattr(ours, k)
            scale = float(a.abs().max())
            assert float((a - b).abs().max()) <= 1e-14 * scale, (gen, k)
            differs |= not torch.equal(a, b)
        assert torch.equal(ref.population.values, ours.population.values)  # same samples
    assert len(h_seen) == 25
    if stall:
        assert h_seen[1:] == [0.0] * 24
    else:
        assert 1.0 in h_seen  # (the rank-one path ran, not only the stalled early steps)
    assert differs  # (it is a different rounding, not EvoTorch's code run twice)


def test_compiled_searcher_is_deterministic_and_resumes_bit_identically():
    def make():
        return make_searcher(rosen, 30, seed=7, center=np.full(30, 0.4), stdev=0.1, popsize=10,
                             separable=False, resample=False, compiled=True)  # fmt: skip

    a, b = make(), make()
    for _ in range(14):
        a.step()
    for _ in range(7):
        b.step()
    c = make()
    set_state(c, get_state(b))
    for _ in range(7):
        c.step()
    for k in STATE:
        assert torch.equal(getattr(a, k), getattr(c, k)), k


def test_compiled_searcher_optimises_as_well_as_evotorchs():
    """Same samples, same maths: after 150 generations on a curved valley both reach the
    same loss (to 1e-9; measured 9e-16 apart: no ranking differed)."""
    best = {}
    for compiled in (False, True):
        s = make_searcher(rosen, 12, seed=2, center=np.full(12, 0.3), stdev=0.1, popsize=12,
                          separable=False, resample=False, compiled=compiled)  # fmt: skip
        for _ in range(150):
            s.step()
        best[compiled] = float(rosen(s.m.numpy()[None])[0])
    assert best[True] < 0.1 * float(rosen(np.full((1, 12), 0.3))[0])
    assert best[True] == pytest.approx(best[False], rel=1e-9)


def test_compiled_step_needs_a_full_covariance():
    with pytest.raises(ValueError, match="full covariance"):
        make_searcher(rosen, 10, seed=1, center=np.full(10, 0.5), stdev=0.1, popsize=8,
                      separable=True, resample=False, compiled=True)  # fmt: skip


CFG = TrainConfig(net="pd", hidden="lif", generations=20, seed=3, test_every=5,
                  checkpoint_every=5, popsize=12, cma_step="compiled")  # fmt: skip


@pytest.fixture(scope="module")
def data():
    ds = D.build("pd", count=4, seed=5)
    ds.test[0] = D.Sequence(ds.test[0].error[:1200], ds.test[0].target[:1200], {})
    return ds


def test_compiled_training_resumes_exactly_and_records_its_step(tmp_path, data):
    assert resumed_equals_straight(CFG, data, tmp_path, 10).searcher.compiled
    prov = ControllerFile.load(tmp_path / "straight" / "snn_pd_lif.json").provenance
    assert prov["config"]["cma_step"] == "compiled"
    with pytest.raises(ConfigError, match="cma_step"):  # resumed as the EvoTorch step
        Trainer(dataclasses.replace(CFG, cma_step="evotorch"), data,
                tmp_path / "resumed").resume()  # fmt: skip


def test_training_config_refuses_an_unknown_step_and_a_compiled_separable_run():
    """Refused when the config is made (before a sweep starts its tasks or a run its
    folder), with the way out: an explicit separable covariance, or a net whose genes
    ``auto`` gives a separable one (IWTA/pair, 2,001 genes)."""
    with pytest.raises(ConfigError, match="cma_step"):
        dataclasses.replace(CFG, cma_step="fast")
    with pytest.raises(ConfigError, match=r"cma_step.*full covariance.*--covariance full"):
        dataclasses.replace(CFG, covariance="separable")
    with pytest.raises(ConfigError, match=r"cma_step.*2001 genes"):
        dataclasses.replace(CFG, hidden="iwta")
    assert dataclasses.replace(CFG, hidden="iwta", covariance="full").cma_step == "compiled"


def test_checkpoint_from_before_cma_step_existed_resumes_as_evotorchs_step(tmp_path, data):
    cfg = dataclasses.replace(CFG, cma_step="evotorch", generations=5)
    Trainer(cfg, data, tmp_path / "run").run(progress=False)
    drop_config_field(tmp_path / "run" / "checkpoint.npz", "cma_step")
    again = Trainer(cfg, data, tmp_path / "run")
    again.resume()
    assert again.generation == 5 and not again.searcher.compiled
    with pytest.raises(ConfigError, match="cma_step"):
        Trainer(dataclasses.replace(cfg, cma_step="compiled"), data, tmp_path / "run").resume()


def test_cli_trains_with_the_compiled_step_and_refuses_an_unknown_one(tmp_path, data, capsys):
    from blimp_snn_ros.cli import main

    data.save(tmp_path / "data")
    args = ["train", "--net", "pd", "--hidden", "lif", "--data", str(tmp_path / "data"),
            "--generations", "3", "--popsize", "6", "--quiet", "--out", str(tmp_path / "t")]
    assert main([*args, "--cma-step", "compiled"]) == 0
    prov = ControllerFile.load(tmp_path / "t" / "snn_pd_lif.json").provenance
    assert prov["config"]["cma_step"] == "compiled"
    assert main([*args, "--cma-step", "fast"]) == 2  # argparse's usage error
    assert "invalid choice: 'fast'" in capsys.readouterr().err


def test_sweep_gives_compiled_sessions_their_own_folder(tmp_path):
    from blimp_snn_core.training.sweep import session_dir

    cfg = TrainConfig(net="pd", hidden="lif")
    names = [session_dir(tmp_path, dataclasses.replace(cfg, precision=p, cma_step=c)).name
             for p, c in (("float64", "evotorch"), ("float64", "compiled"),
                          ("float32", "compiled"))]  # fmt: skip
    assert names == ["pd_lif_pair_s000", "pd_lif_pair_s000_compiled",
                     "pd_lif_pair_s000_float32_compiled"]  # fmt: skip


def test_sweep_skips_a_finished_session_only_for_its_own_step(tmp_path):
    """A ``result.json`` written before ``cma_step`` existed is EvoTorch's step's; the
    compiled config refuses it with the field named instead of reporting it as its own."""
    from blimp_snn_core.training.sweep import train_session

    cfg = TrainConfig(net="pd", hidden="lif", generations=3)
    old = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("cma_step", "precision")}
    (tmp_path / "result.json").write_text(json.dumps({**old, "test_loss": 0.5}))
    assert train_session(dataclasses.asdict(cfg), "unused", str(tmp_path))["test_loss"] == 0.5
    with pytest.raises(ConfigError, match="cma_step"):
        train_session(dataclasses.asdict(dataclasses.replace(cfg, cma_step="compiled")),
                      "unused", str(tmp_path))  # fmt: skip


def test_sweep_cli_refuses_a_compiled_separable_net_before_building_anything(tmp_path, capsys):
    """``sweep --cma-step compiled`` over every hidden type (the default list): exit 2 with
    the field and the way out, and no dataset or folder written."""
    from blimp_snn_ros.cli import main

    out = tmp_path / "sweep"
    assert main(["sweep", "--cma-step", "compiled", "--out", str(out), "--seeds", "1",
                 "--generations", "2"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "cma_step" in err and "--covariance full" in err
    assert not out.exists()
