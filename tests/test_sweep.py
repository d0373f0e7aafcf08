"""A tiny sweep on local Ray: one task per session, summary table, resumable."""

from __future__ import annotations

import dataclasses
import json

import pytest

from blimp_snn_core import dataset as D
from blimp_snn_core.training.sweep import run_sweep, summarize, train_session
from blimp_snn_core.training.trainer import TrainConfig

pytest.importorskip("ray")


def test_tiny_sweep_on_local_ray(tmp_path):
    ds = D.build("pd", count=2, seed=1)
    ds.test[0] = D.Sequence(ds.test[0].error[:600], ds.test[0].target[:600], {})
    ds.save(tmp_path / "data" / "pd")
    configs = [
        TrainConfig(net="pd", hidden=h, seed=s, generations=4, popsize=8, test_every=2)
        for h in ("lif", "iwta")
        for s in (0, 1)
    ]
    results = run_sweep(configs, {"pd": tmp_path / "data" / "pd"}, tmp_path / "sweep", num_cpus=2)
    assert len(results) == 4 and all(r["finished"] for r in results)
    rows = summarize(results)
    assert [(r["hidden"], r["seeds"]) for r in rows] == [("iwta", 2), ("lif", 2)]
    assert all(r["best"] <= r["median"] for r in rows)
    md = (tmp_path / "sweep" / "summary.md").read_text()
    assert "| PD | LIF | pair | 2 |" in md and "0.68" in md
    run_dir = tmp_path / "sweep" / "runs" / "pd_lif_pair_s000"
    assert json.loads((run_dir / "result.json").read_text())["test_loss"] == pytest.approx(
        next(r for r in results if r["hidden"] == "lif" and r["seed"] == 0)["test_loss"]
    )
    # Sessions are resumable: a finished one is only re-read, never trained again.
    (run_dir / "checkpoint.npz").unlink()
    cfg = next(c for c in configs if c.hidden == "lif" and c.seed == 0)
    again = train_session(dataclasses.asdict(cfg), str(tmp_path / "data" / "pd"), str(run_dir))
    assert again["test_loss"] == results[configs.index(cfg)]["test_loss"]
    assert not (run_dir / "checkpoint.npz").exists()


def test_a_finished_session_is_skipped_only_for_its_own_config(tmp_path):
    """A float32 session has its own folder; ``result.json`` of another config (here the
    float64 run's) is refused with the field named, never reported as this one's; a
    result written before ``precision`` existed still counts as the float64 run's."""
    from blimp_snn_core.errors import ConfigError
    from blimp_snn_core.training.sweep import session_dir

    cfg64 = TrainConfig(net="pd", hidden="lif", generations=3)
    cfg32 = dataclasses.replace(cfg64, precision="float32")
    assert session_dir(tmp_path, cfg64).name == "pd_lif_pair_s000"
    assert session_dir(tmp_path, cfg32).name == "pd_lif_pair_s000_float32"
    run = tmp_path / "run"
    run.mkdir()
    old = {k: v for k, v in dataclasses.asdict(cfg64).items() if k != "precision"}
    (run / "result.json").write_text(json.dumps({**old, "test_loss": 0.5}))
    assert train_session(dataclasses.asdict(cfg64), "unused", str(run))["test_loss"] == 0.5
    with pytest.raises(ConfigError, match="precision"):
        train_session(dataclasses.asdict(cfg32), "unused", str(run))
