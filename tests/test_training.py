"""CMA-ES training: bounds, determinism, checkpoint/resume, interruption, outputs."""

from __future__ import annotations

import dataclasses
import filecmp
import json

import numpy as np
import pytest
import torch

from blimp_snn_core import dataset as D
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.training.cmaes import (
    CMAES,
    clip_penalty,
    get_state,
    make_searcher,
    set_state,
)
from blimp_snn_core.training.trainer import TrainConfig, Trainer

CFG = TrainConfig(net="pd", hidden="lif", generations=24, seed=3, test_every=8,
                  checkpoint_every=8, popsize=12)  # fmt: skip


@pytest.fixture(scope="module")
def data():
    ds = D.build("pd", count=4, seed=5)
    ds.test[0] = D.Sequence(ds.test[0].error[:1200], ds.test[0].target[:1200], {})
    return ds


def sphere(genes: np.ndarray) -> np.ndarray:
    return np.sum((genes - 0.9) ** 2, axis=1)


def test_clip_penalty_clips_and_charges_distance_outside():
    x = np.array([[-0.5, 0.5, 1.25], [0.1, 0.2, 0.3]])
    clipped, pen = clip_penalty(x, 2.0)
    np.testing.assert_array_equal(clipped, [[0.0, 0.5, 1.0], [0.1, 0.2, 0.3]])
    np.testing.assert_allclose(pen, [2.0 * (0.25 + 0.0625), 0.0])


def test_resampling_keeps_every_sample_inside_bounds():
    s = make_searcher(sphere, 200, seed=1, center=np.full(200, 0.98), stdev=0.3, popsize=20,
                      separable=True, resample=True)  # fmt: skip
    for _ in range(5):
        s.step()
        v = s.population.values
        assert bool(((v >= 0) & (v <= 1)).all())


def test_resampling_needs_a_separable_covariance():
    with pytest.raises(ValueError, match="separable"):
        make_searcher(sphere, 10, seed=1, center=np.full(10, 0.5), stdev=0.1, popsize=8,
                      separable=False, resample=True)  # fmt: skip


@pytest.mark.parametrize("separable", [False, True])
def test_searcher_state_round_trip_continues_bit_identically(separable):
    def make():
        return make_searcher(sphere, 30, seed=7, center=np.full(30, 0.5), stdev=0.1,
                             popsize=10, separable=separable, resample=False)  # fmt: skip

    a, b = make(), make()
    for _ in range(12):
        a.step()
    for _ in range(6):
        b.step()
    st = get_state(b)
    c = make()
    set_state(c, st)
    for _ in range(6):
        c.step()
    assert torch.equal(a.m, c.m) and torch.equal(a.C, c.C) and torch.equal(a.sigma, c.sigma)


def test_full_covariance_update_matches_stock_evotorch():
    """Same maths as EvoTorch's update_C (its (popsize, d, d) sum rounds differently)."""

    def make():
        return make_searcher(sphere, 40, seed=2, center=np.full(40, 0.5), stdev=0.1,
                             popsize=16, separable=False, resample=False)  # fmt: skip

    ours, stock = make(), make()
    stock.update_C = CMAES.update_C.__get__(stock)
    for _ in range(3):
        ours.step()
        stock.step()
        torch.testing.assert_close(ours.C, stock.C, rtol=1e-10, atol=1e-13)
        torch.testing.assert_close(ours.m, stock.m, rtol=1e-10, atol=1e-13)


def test_rank_mu_product_over_weighted_rows_is_bit_identical():
    """Leaving out zero-weight rows (kept in order) changes no bit of (Y^T W) Y at the size
    training uses (popsize 50, d = 361) and at 12 x 30; below that MKL's small-matrix
    kernels may group the sum otherwise (17 x 5: 7e-17 apart on an AMD EPYC, equal on the
    AVX-512 machine before), so there only to rounding. Either way the step stays the same
    maths; its bit-identity to EvoTorch's step does not rest on this (both use this update)."""
    g = torch.Generator().manual_seed(0)
    for pop, d in ((50, 361), (12, 30), (17, 5)):
        ys = torch.randn(pop, d, generator=g, dtype=torch.float64)
        w = torch.zeros(pop, dtype=torch.float64)
        w[torch.randperm(pop, generator=g)[: pop // 2]] = torch.rand(
            pop // 2, generator=g, dtype=torch.float64
        )
        keep = torch.nonzero(w).squeeze(1)
        full, kept = (ys.T * w) @ ys, (ys[keep].T * w[keep]) @ ys[keep]
        if d >= 30:
            assert torch.equal(full, kept), (pop, d)
        else:
            assert torch.allclose(full, kept, rtol=0, atol=1e-15 * float(full.abs().max()))


STATE = ("m", "C", "A", "sigma", "p_sigma", "p_c")


@pytest.mark.parametrize(
    "fast, fused, prefetch, separable",
    [(True, True, True, False), (True, True, False, False), (True, False, True, False),
     (False, True, False, False), (True, True, True, True), (True, True, False, True)],
)  # fmt: skip
def test_streamlined_step_and_fused_update_are_bit_identical(fast, fused, prefetch, separable):
    """Our step, sampling (prefetched or not), ranking and compiled C update change no bit
    against EvoTorch's own step and sampling with the torch update passes."""

    def make(fast, fused, prefetch):
        s = make_searcher(sphere, 61, seed=4, center=np.full(61, 0.5), stdev=0.1,
                          popsize=20, separable=separable, resample=False)  # fmt: skip
        s.fast, s.fused, s.prefetch = fast, fused, prefetch
        return s

    ours, ref = make(fast, fused, prefetch), make(False, False, False)
    for _ in range(12):
        ours.step()
        ref.step()
        for k in STATE:
            assert torch.equal(getattr(ours, k), getattr(ref, k)), k
        assert torch.equal(ours.population.evals, ref.population.evals)
        np.testing.assert_array_equal(get_state(ours)["cma_rng"], get_state(ref)["cma_rng"])
    assert (ours._pending is not None) == (fast and prefetch)


def test_prefetch_by_default_with_either_covariance_but_not_when_resampling(monkeypatch):
    """The default prefetch rule; a one-thread job (a sweep's task) with a full covariance
    draws in line."""
    from blimp_snn_core.training import cmaes

    monkeypatch.setattr(cmaes, "_spinning_pool", lambda: False)  # (whatever ran before)
    for spare in (True, False):
        monkeypatch.setattr(cmaes, "_spare_core", lambda spare=spare: spare)
        for separable in (False, True):
            s = make_searcher(sphere, 30, seed=3, center=np.full(30, 0.5), stdev=0.1,
                              popsize=10, separable=separable, resample=False)  # fmt: skip
            s.step()
            # a full covariance prefetches only with a core to spare (not a sweep's task)
            assert (s._pending is not None) == (separable or spare)
    r = make_searcher(sphere, 30, seed=3, center=np.full(30, 0.5), stdev=0.1, popsize=10,
                      separable=True, resample=True)  # fmt: skip
    r.step()
    assert r._pending is None  # resampling draws between generations: never prefetched


def test_spare_core_reads_numbas_thread_count_without_starting_its_pool():
    """One numba thread (a sweep task, NUMBA_NUM_THREADS=1): no spare core; asking must not
    launch numba's pool (that would pick its default OpenMP layer before ours)."""
    import os
    import subprocess
    import sys

    code = (
        "import numba\n"
        "from blimp_snn_core.training import cmaes\n"
        "print(cmaes._spare_core())\n"
        "try:\n"
        "    numba.threading_layer()\n"
        "    print('launched')\n"
        "except ValueError:\n"
        "    print('not launched')\n"
    )
    for n, want in (("1", "False"), ("2", "True")):
        env = {**os.environ, "NUMBA_NUM_THREADS": n}
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, timeout=120, check=True)  # fmt: skip
        assert out.stdout.split() == [want, "not", "launched"]


def test_no_default_prefetch_beside_a_spinning_openmp_pool(monkeypatch):
    import numba

    from blimp_snn_core.training import cmaes

    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    monkeypatch.setattr(numba, "threading_layer", lambda: "omp")
    monkeypatch.setattr(numba, "get_num_threads", lambda: 2)  # (whatever ran before)
    assert cmaes._spinning_pool()
    for separable in (False, True):
        s = make_searcher(sphere, 30, seed=3, center=np.full(30, 0.5), stdev=0.1,
                          popsize=10, separable=separable, resample=False)  # fmt: skip
        s.step()
        assert s._pending is None
    monkeypatch.setattr(numba, "get_num_threads", lambda: 1)  # a team of one: nothing spins
    assert not cmaes._spinning_pool()
    monkeypatch.setattr(numba, "get_num_threads", lambda: 2)
    monkeypatch.setenv("OMP_WAIT_POLICY", "PASSIVE")  # sleeping OpenMP threads: prefetch
    assert not cmaes._spinning_pool()
    monkeypatch.setattr(numba, "threading_layer", lambda: "workqueue")
    assert not cmaes._spinning_pool()


@pytest.mark.parametrize("separable", [False, True])
def test_prefetched_draw_is_rewound_for_a_checkpoint_and_a_changed_sample_size(separable):
    """A checkpoint taken while the next draw is prefetched saves the generator's state
    from before it, so the resumed searcher draws the same numbers; a sample of another
    size discards the prefetch as if it had never been drawn."""

    def make():
        return make_searcher(sphere, 30, seed=9, center=np.full(30, 0.5), stdev=0.1,
                             popsize=10, separable=separable, resample=False)  # fmt: skip

    a, b = make(), make()
    a.prefetch, b.prefetch = True, False
    for _ in range(5):
        a.step()
        b.step()
    assert a._pending is not None and b._pending is None
    st = get_state(a)
    np.testing.assert_array_equal(st["cma_rng"], get_state(b)["cma_rng"])
    c = make()
    set_state(c, st)
    for _ in range(4):
        a.step()
        b.step()
        c.step()
    for k in STATE:
        assert torch.equal(getattr(a, k), getattr(b, k)), k
        assert torch.equal(getattr(c, k), getattr(b, k)), k
    # another size: the prefetched 10 rows are dropped and the generator rewound
    zs_a = a.sample_distribution(7)[0]
    zs_b = b.sample_distribution(7)[0]
    assert torch.equal(zs_a, zs_b)


def test_our_searcher_follows_unmodified_evotorch_cmaes():
    """Against EvoTorch's CMAES class itself (its rank-mu sum rounds differently)."""

    def make():
        return make_searcher(sphere, 40, seed=2, center=np.full(40, 0.5), stdev=0.1,
                             popsize=16, separable=False, resample=False)  # fmt: skip

    ours, stock = make(), make()
    stock.__class__ = CMAES  # every method EvoTorch's own
    for _ in range(5):
        ours.step()
        stock.step()
        for k in STATE:
            torch.testing.assert_close(getattr(ours, k), getattr(stock, k),
                                       rtol=1e-10, atol=1e-13)  # fmt: skip


def test_training_reduces_loss_and_writes_a_loadable_controller(tmp_path, data):
    cfg = dataclasses.replace(CFG, generations=40, popsize=16)
    tr = Trainer(cfg, data, tmp_path / "run")
    assert tr.run(progress=False)
    tested = [r for r in tr.rows if r["test_mean"] != ""]
    assert tested[-1]["best_test"] < tested[0]["test_mean"]
    cf = ControllerFile.load(tmp_path / "run" / "snn_pd_lif.json")
    assert cf.provenance["generations"] == 40 and cf.provenance["seed"] == 3
    assert cf.provenance["test_loss"] == pytest.approx(tr.best_test)
    assert cf.provenance["test_loss"] == pytest.approx(float(tr.test_loss(tr.best_genes)[0]))
    assert (tmp_path / "run" / "curve.png").stat().st_size > 1000
    assert (tmp_path / "run" / "log.csv").read_text().count("\n") == 41


def test_a_run_shorter_than_test_every_writes_an_untested_controller(tmp_path, data):
    """No test ran: the file says so (test_loss null) instead of failing on an infinite loss."""
    tr = Trainer(dataclasses.replace(CFG, generations=3), data, tmp_path / "run")
    assert tr.run(progress=False)
    cf = ControllerFile.load(tmp_path / "run" / "snn_pd_lif.json")
    assert cf.provenance["test_loss"] is None and cf.provenance["generations"] == 3
    assert set(tr.outputs) == {"snn_pd_lif.json", "log", "curve"}


def test_cli_says_untested_for_a_run_shorter_than_test_every(tmp_path, data, capsys):
    from blimp_snn_ros.cli import main

    data.save(tmp_path / "data")
    rc = main(["train", "--net", "pd", "--hidden", "lif", "--data", str(tmp_path / "data"),
               "--generations", "2", "--popsize", "6", "--test-every", "5", "--quiet",
               "--out", str(tmp_path / "t")])  # fmt: skip
    assert rc == 0 and "untested" in capsys.readouterr().out


def test_same_seed_gives_identical_files(tmp_path, data):
    for name in ("a", "b"):
        Trainer(CFG, data, tmp_path / name).run(progress=False)
    assert filecmp.cmp(tmp_path / "a" / "snn_pd_lif.json", tmp_path / "b" / "snn_pd_lif.json",
                       shallow=False)  # fmt: skip


def stop_at(tr: Trainer, generation: int) -> None:
    """Make ``tr`` receive a stop request (what SIGINT does) after ``generation``."""
    real_step = tr.step

    def step_then_interrupt():
        row = real_step()
        if tr.generation == generation:
            tr._request_stop(2, None)
        return row

    tr.step = step_then_interrupt


def same_run(a, b) -> bool:
    """Same controller file and the same log, elapsed times aside."""
    if not filecmp.cmp(a / "snn_pd_lif.json", b / "snn_pd_lif.json", shallow=False):
        return False
    rows = [
        [",".join(r.split(",")[:-1]) for r in (d / "log.csv").read_text().splitlines()]
        for d in (a, b)
    ]
    return rows[0] == rows[1]


def resumed_equals_straight(cfg: TrainConfig, data, tmp_path, stop: int) -> Trainer:
    """Train ``cfg`` straight (``tmp_path / "straight"``) and stopped after ``stop``
    generations then resumed (``"resumed"``); assert both give the same files; return the
    resumed trainer."""
    Trainer(cfg, data, tmp_path / "straight").run(progress=False)
    first = Trainer(cfg, data, tmp_path / "resumed")
    stop_at(first, stop)
    assert first.run(progress=False) is False
    second = Trainer(cfg, data, tmp_path / "resumed")
    second.resume()
    assert second.run(progress=False)
    assert same_run(tmp_path / "straight", tmp_path / "resumed")
    return second


@pytest.mark.parametrize("covariance", ["full", "separable"])
def test_interrupted_then_resumed_equals_uninterrupted(tmp_path, data, covariance):
    cfg = dataclasses.replace(CFG, covariance=covariance)
    Trainer(cfg, data, tmp_path / "straight").run(progress=False)
    first = Trainer(cfg, data, tmp_path / "resumed")
    stop_at(first, 13)  # between checkpoints and test points
    assert first.run(progress=False) is False
    second = Trainer(cfg, data, tmp_path / "resumed")
    second.resume()
    assert second.generation == 13
    assert second.run(progress=False)
    assert same_run(tmp_path / "straight", tmp_path / "resumed")


def test_extending_a_finished_run_equals_a_longer_run(tmp_path, data):
    Trainer(CFG, data, tmp_path / "straight").run(progress=False)
    Trainer(dataclasses.replace(CFG, generations=16), data, tmp_path / "ext").run(progress=False)
    longer = Trainer(CFG, data, tmp_path / "ext")
    longer.resume()
    longer.run(progress=False)
    assert same_run(tmp_path / "straight", tmp_path / "ext")


def test_stop_request_leaves_checkpoint_and_best_controller(tmp_path, data):
    tr = Trainer(CFG, data, tmp_path / "run")
    stop_at(tr, 10)
    assert tr.run(progress=False) is False
    assert tr.generation == 10
    ControllerFile.load(tmp_path / "run" / "snn_pd_lif.json")
    again = Trainer(CFG, data, tmp_path / "run")
    again.resume()
    assert again.generation == 10


def test_resume_with_other_config_is_refused(tmp_path, data):
    Trainer(dataclasses.replace(CFG, generations=8), data, tmp_path / "run").run(progress=False)
    other = Trainer(dataclasses.replace(CFG, seed=4), data, tmp_path / "run")
    with pytest.raises(ConfigError, match="seed"):
        other.resume()


def test_float32_training_runs_resumes_and_records_its_precision(tmp_path, data):
    """``precision: float32`` simulates in float32 (the loss stays float64), resumes
    exactly, and says so in the controller's provenance; resuming it as float64 is
    refused; an unknown precision is refused with the field named."""
    cfg = dataclasses.replace(CFG, precision="float32")
    second = resumed_equals_straight(cfg, data, tmp_path, 13)
    prov = ControllerFile.load(tmp_path / "straight" / "snn_pd_lif.json").provenance
    assert prov["config"]["precision"] == "float32"
    f32 = Trainer(cfg, data, tmp_path / "x").evaluate(second.best_genes, data.test[0].error,
                                                      data.test[0].target)  # fmt: skip
    f64 = Trainer(CFG, data, tmp_path / "y").evaluate(second.best_genes, data.test[0].error,
                                                      data.test[0].target)  # fmt: skip
    assert f32.dtype == np.float64 and abs(f32[0] - f64[0]) < 1e-4 * abs(f64[0]) and f32 != f64
    with pytest.raises(ConfigError, match="precision"):
        Trainer(CFG, data, tmp_path / "resumed").resume()
    with pytest.raises(ConfigError, match="precision"):
        dataclasses.replace(CFG, precision="float16")


def drop_config_field(path, field: str) -> None:
    """Rewrite the checkpoint at ``path`` as one written before ``field`` existed."""
    with np.load(path) as z:
        st = {k: z[k] for k in z.files}
    meta = json.loads(str(st["meta"]))
    del meta["config"][field]
    st["meta"] = np.array(json.dumps(meta))
    np.savez(path, **st)


def test_checkpoint_from_before_a_config_field_existed_resumes_with_its_default(tmp_path, data):
    """A checkpoint written before ``precision`` existed (its config lacks the key) resumes
    as the default, float64, the only arithmetic there was."""
    first = Trainer(dataclasses.replace(CFG, generations=8), data, tmp_path / "run")
    first.run(progress=False)
    drop_config_field(tmp_path / "run" / "checkpoint.npz", "precision")
    again = Trainer(CFG, data, tmp_path / "run")
    again.resume()
    assert again.generation == 8
    with pytest.raises(ConfigError, match="precision"):
        Trainer(dataclasses.replace(CFG, precision="float32"), data, tmp_path / "run").resume()


def test_resume_without_checkpoint_names_the_file(tmp_path, data):
    with pytest.raises(ConfigError, match=r"checkpoint.npz: no checkpoint"):
        Trainer(CFG, data, tmp_path / "empty").resume()


def test_dataset_of_the_wrong_kind_is_refused(tmp_path, data):
    with pytest.raises(ConfigError, match="kind"):
        Trainer(dataclasses.replace(CFG, net="i"), data, tmp_path / "x")


def _continue_in_child(searcher, steps, queue):  # (runs in a forked child)
    for _ in range(steps):
        searcher.step()
    queue.put(searcher.m.numpy().copy())


def test_a_forked_child_redraws_a_pending_prefetch_and_continues_identically():
    """A fork while a draw is prefetched: the child has no helper thread, so it redraws
    from the state saved before the draw (the same numbers) and prefetches anew."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    s = make_searcher(sphere, 30, seed=5, center=np.full(30, 0.5), stdev=0.1, popsize=10,
                      separable=True, resample=False)  # fmt: skip
    s.prefetch = True
    for _ in range(3):
        s.step()
    assert s._pending is not None
    q = ctx.Queue()
    child = ctx.Process(target=_continue_in_child, args=(s, 4, q))
    child.start()
    try:
        m_child = q.get(timeout=60)
    finally:
        child.join(timeout=60)
        if child.is_alive():
            child.kill()
    for _ in range(4):
        s.step()
    np.testing.assert_array_equal(m_child, s.m.numpy())


def test_a_sweep_session_chooses_the_threading_layer_before_the_thread_count(tmp_path):
    """train_session sets one numba thread; setting it starts numba's pool, so the layer
    must be chosen first (a fresh process: the first start decides)."""
    import os
    import subprocess
    import sys

    done = {**dataclasses.asdict(TrainConfig(generations=3)), "test_loss": 0.5}
    (tmp_path / "result.json").write_text(json.dumps(done))  # finished: returns at once
    code = (
        "import numba, sys\n"
        "from blimp_snn_core.training.sweep import train_session\n"
        "train_session({'generations': 3}, 'unused', sys.argv[1])\n"
        "print(numba.threading_layer())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], env=env,
                         capture_output=True, text=True, timeout=120, check=True)  # fmt: skip
    assert out.stdout.strip().splitlines()[-1] == "workqueue"
