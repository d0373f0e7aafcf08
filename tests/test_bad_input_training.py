"""Bad input on the training side: a clear one-line error naming the file and field, exit
2, nothing written, never a traceback (checkpoints, log.csv, datasets, configs, paths)."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")
pytest.importorskip("evotorch")

from blimp_snn_core import dataset as D
from blimp_snn_core.errors import ConfigError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.spec import NetSpec
from blimp_snn_core.training.evolve import (
    INTEGRATOR_BLOCKS,
    EvolveConfig,
    free_mask,
)
from blimp_snn_core.training.trainer import TrainConfig, Trainer
from blimp_snn_ros.cli import main

CFG = TrainConfig(net="pd", hidden="lif", generations=4, popsize=6, seed=2, test_every=2,
                  checkpoint_every=2)  # fmt: skip
"""The run every resume test starts from: 4 generations, checkpointed at 4."""


def tiny_dataset() -> D.Dataset:
    """Three 20 s training sequences and one 30 s test sequence (fast to train on)."""
    errs, infos = D.held_errors("pd", 4, 20.0, seed=7)
    seqs = D.from_errors("pd", errs, infos)
    test = D.from_errors("pd", *D.held_errors("pd", 1, 30.0, seed=8))
    return D.Dataset("pd", 0.1, seqs[:3], test, {"seed": 7, "recipe": "behaviour"})


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> dict[str, Path]:
    """A saved dataset folder and a finished 4-generation training run."""
    root = tmp_path_factory.mktemp("made")
    ds = tiny_dataset()
    data = ds.save(root / "data")
    Trainer(CFG, ds, root / "run").run(progress=False)
    return {"data": data, "run": root / "run"}


def train_args(made: dict[str, Path], out: Path, *extra: str) -> list[str]:
    return ["train", "--net", "pd", "--hidden", "lif", "--generations", "6", "--popsize", "6",
            "--seed", "2", "--test-every", "2", "--checkpoint-every", "2", "--data",
            str(made["data"]), "--out", str(out), "--quiet", *extra]  # fmt: skip


def copy_run(made: dict[str, Path], tmp_path: Path) -> Path:
    return Path(shutil.copytree(made["run"], tmp_path / "run"))


def snapshot(folder: Path) -> dict[str, str]:
    """File name -> digest: what "nothing written" compares."""
    return {p.name: hashlib.md5(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def refused(args: list[str], capsys, *words: str) -> str:
    """Run the CLI, assert exit 2 with one stderr line holding ``words``; return it."""
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    for w in words:
        assert w in err[0], err[0]
    return err[0]


def rewrite_checkpoint(path: Path, change) -> None:
    with np.load(path) as z:
        st = {k: z[k] for k in z.files}
    change(st)
    np.savez(path, **st)


def meta_edit(edit):
    def change(st):
        meta = json.loads(str(st["meta"]))
        edit(meta)
        st["meta"] = np.array(json.dumps(meta))

    return change


# -- defect 1: a truncated or corrupt checkpoint ------------------------------------------


@pytest.mark.parametrize("cut", [0, 1, 4, 100, 0.5, -22, -1])
def test_cut_checkpoint_is_refused_naming_it_and_nothing_is_written(made, tmp_path, capsys,
                                                                    cut):  # fmt: skip
    run = copy_run(made, tmp_path)
    ck = (run / "checkpoint.npz").read_bytes()
    at = int(len(ck) * cut) if isinstance(cut, float) else cut % len(ck) if cut < 0 else cut
    (run / "checkpoint.npz").write_bytes(ck[:at])
    before = snapshot(run)
    line = refused(train_args(made, run, "--resume"), capsys, "checkpoint.npz")
    assert "pickled" not in line  # (numpy's misleading word for a file cut to 1-3 bytes)
    assert snapshot(run) == before


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda st: st.pop("meta"), "meta"),
        (lambda st: st.__setitem__("meta", np.array('{"config":')), "meta"),
        (meta_edit(lambda m: m.pop("generation")), "meta.generation"),
        (meta_edit(lambda m: m.__setitem__("generation", "x")), "meta.generation"),
        (meta_edit(lambda m: m.__setitem__("pick_rng", {})), "meta.pick_rng"),
        (meta_edit(lambda m: m.__setitem__("config", [])), "meta.config"),
        (meta_edit(lambda m: m.__setitem__("elapsed_s", "soon")), "meta.elapsed_s"),
        (lambda st: st.pop("cma_C"), "cma_C"),
        (lambda st: st.__setitem__("cma_m", st["cma_m"][:-1]), "cma_m"),
        (lambda st: st.__setitem__("cma_m", st["cma_m"] * np.nan), "cma_m"),
        (lambda st: st.__setitem__("cma_sigma", -st["cma_sigma"]), "cma_sigma"),
        (lambda st: st.__setitem__("cma_rng", st["cma_rng"][:10]), "cma_rng"),
        (lambda st: st.__setitem__("best_genes", st["best_genes"][:-3]), "best_genes"),
        (lambda st: st.__setitem__("best_genes", np.array(["a"] * st["best_genes"].size)),
         "best_genes"),
    ],
)  # fmt: skip
def test_checkpoint_with_bad_contents_names_the_field(made, tmp_path, capsys, change, field):
    run = copy_run(made, tmp_path)
    rewrite_checkpoint(run / "checkpoint.npz", change)
    before = snapshot(run)
    refused(train_args(made, run, "--resume"), capsys, "checkpoint.npz", f": {field}:")
    assert snapshot(run) == before


def test_a_refused_resume_leaves_the_session_as_built(made, tmp_path):
    run = copy_run(made, tmp_path)
    rewrite_checkpoint(run / "checkpoint.npz", meta_edit(lambda m: m.__setitem__("pick_rng", {})))
    tr = Trainer(CFG, tiny_dataset(), run)
    m0 = tr.searcher.m.clone()
    with pytest.raises(ConfigError, match="pick_rng"):
        tr.resume()
    assert tr.generation == 0 and bool((tr.searcher.m == m0).all())


# -- defect 2: log.csv cut, emptied or missing ----------------------------------------------


def log_lines(run: Path) -> list[str]:
    return [r.split(",")[0] for r in (run / "log.csv").read_text().splitlines()[1:]]


def test_log_cut_mid_last_row_drops_it_with_a_warning(made, tmp_path, capsys):
    run = copy_run(made, tmp_path)
    text = (run / "log.csv").read_text()
    (run / "log.csv").write_text(text[: text.rstrip().rfind("\n") + 12])  # gen 4 cut short
    capsys.readouterr()
    assert main(train_args(made, run, "--resume")) == 0
    err = capsys.readouterr().err
    assert "log.csv: line 5 is cut short" in err
    assert "log.csv: lacks generations 4 of the 4" in err
    assert log_lines(run) == ["1", "2", "3", "5", "6"]


@pytest.mark.parametrize("damage", ["missing", "empty", "cut header"])
def test_log_without_the_checkpoints_generations_is_reported(made, tmp_path, capsys, damage):
    """The checkpoint alone decides the run; the lost record is named, not silent."""
    run = copy_run(made, tmp_path)
    log = run / "log.csv"
    if damage == "missing":
        log.unlink()
    else:
        log.write_text("" if damage == "empty" else log.read_text()[:30])
    capsys.readouterr()
    assert main(train_args(made, run, "--resume")) == 0
    err = capsys.readouterr().err
    assert f"warning: {log}: lacks generations 1-4 of the 4 in checkpoint.npz" in err
    assert log_lines(run) == ["5", "6"]


def test_corrupt_log_row_is_refused_naming_the_line(made, tmp_path, capsys):
    run = copy_run(made, tmp_path)
    lines = (run / "log.csv").read_text().splitlines(keepends=True)
    lines[2] = lines[2].replace(",0.", ",x.", 1)
    (run / "log.csv").write_text("".join(lines))
    before = snapshot(run)
    refused(train_args(made, run, "--resume"), capsys, "log.csv: line 3:", "not a number")
    assert snapshot(run) == before


# -- defect 3: a forgotten --resume ------------------------------------------------------


def test_train_without_resume_refuses_a_folder_holding_a_run(made, tmp_path, capsys):
    run = copy_run(made, tmp_path)
    before = snapshot(run)
    refused(train_args(made, run), capsys, "checkpoint.npz", "--resume")
    assert snapshot(run) == before
    with pytest.raises(ConfigError, match="--resume"):  # the library refuses too
        Trainer(CFG, tiny_dataset(), run).run(progress=False)
    assert snapshot(run) == before
    assert main(train_args(made, run, "--resume")) == 0  # what the message suggests works


@pytest.fixture(scope="module")
def starts(tmp_path_factory) -> dict[str, str]:
    d = tmp_path_factory.mktemp("starts")
    rng = np.random.default_rng(0)
    files = {}
    for kind, hidden in (("pd", "lif"), ("i", "iwta")):
        spec = NetSpec.for_net(kind, hidden, n=6)
        files[kind] = str(ControllerFile(kind, spec, spec.random(rng)).save(d / f"{kind}.json"))
    return files


def evolve_args(starts: dict[str, str], out: Path, *extra: str) -> list[str]:
    return ["evolve", "--pd-file", starts["pd"], "--i-file", starts["i"], "--generations", "2",
            "--popsize", "6", "--blimps", "1", "--flight-s", "20", "--hold-s", "4", "8",
            "--test-flights", "1", "--test-every", "1", "--checkpoint-every", "1",
            "--behaviour-weight", "0", "--quiet", "--out", str(out), *extra]  # fmt: skip


def test_evolve_without_resume_refuses_and_a_cut_checkpoint_is_named(starts, tmp_path, capsys):
    run = tmp_path / "ev"
    assert main(evolve_args(starts, run)) == 0
    before = snapshot(run)
    refused(evolve_args(starts, run), capsys, "checkpoint.npz", "--resume")
    assert snapshot(run) == before
    ck = run / "checkpoint.npz"
    ck.write_bytes(ck.read_bytes()[:500])
    before = snapshot(run)
    refused(evolve_args(starts, run, "--resume"), capsys, "checkpoint.npz", "corrupt")
    assert snapshot(run) == before


# -- defect 4: datasets -------------------------------------------------------------------


def set_meta(key, value):
    def damage(folder: Path) -> None:
        meta = json.loads((folder / "meta.json").read_text())
        if value is KeyError:
            meta.pop(key)
        else:
            meta[key] = value(meta[key]) if callable(value) else value
        (folder / "meta.json").write_text(json.dumps(meta))

    return damage


def set_arrays(dtype_of):
    def damage(folder: Path) -> None:
        arrays = dict(np.load(folder / "train.npz"))
        for k in ("error_000", "target_000"):
            arrays[k] = dtype_of(arrays[k])
        np.savez(folder / "train.npz", **arrays)

    return damage


def cut_train(at: int):
    def damage(folder: Path) -> None:
        b = (folder / "train.npz").read_bytes()
        (folder / "train.npz").write_bytes(b[: at % len(b)] if at < 0 else b[:at])

    return damage


@pytest.mark.parametrize(
    ("damage", "where"),
    [
        (cut_train(0), "train.npz: cannot read: empty file"),
        (cut_train(1), "train.npz: cannot read: not a .npz"),
        (cut_train(100), "train.npz: cannot read: truncated or corrupt"),
        (cut_train(-1), "train.npz: cannot read: truncated or corrupt"),
        (set_meta("dt", KeyError), "meta.json: dt: missing"),
        (set_meta("dt", "abc"), "meta.json: dt: must be a number"),
        (set_meta("dt", -0.1), "meta.json: dt: must be a positive"),
        (set_meta("dt", float("nan")), "meta.json: dt: must be a positive"),
        (set_meta("dt", 5.0), "meta.json: dt: is 5.0 s, but the nets run at the loop's"),
        (set_meta("version", "2"), "meta.json: version:"),
        (set_meta("train", lambda t: ["a"] * len(t)), "meta.json: train[0]: must be a record"),
        (set_meta("train", lambda t: t[:1]), "train.npz: error_001: "),
        (set_arrays(lambda a: np.array(["a"] * 10)), "train.npz: error_000: must be real"),
        (set_arrays(lambda a: a * 1j), "train.npz: error_000: must be real"),
        (set_arrays(lambda a: a > 0), "train.npz: error_000: must be real"),
    ],
)  # fmt: skip
def test_bad_dataset_is_refused_at_load_naming_file_and_field(made, tmp_path, damage, where):
    folder = Path(shutil.copytree(made["data"], tmp_path / "data"))
    damage(folder)
    with pytest.raises(D.DatasetError) as exc:
        D.Dataset.load(folder)
    assert where in str(exc.value)


def test_train_on_a_dataset_with_negative_dt_stops_before_training(made, tmp_path, capsys):
    folder = Path(shutil.copytree(made["data"], tmp_path / "data"))
    set_meta("dt", -0.1)(folder)
    args = train_args(made, tmp_path / "out")
    args[args.index("--data") + 1] = str(folder)
    refused(args, capsys, "meta.json: dt:")
    assert not (tmp_path / "out").exists()


# -- defect 5: evolution config -----------------------------------------------------------


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"flight_s": float("inf")}, "flight_s"),
        ({"flight_s": float("nan")}, "flight_s"),
        ({"hold_s": (15.0, float("inf"))}, "hold_s"),
        ({"behaviour_weight": float("inf")}, "behaviour_weight"),
    ],
)
def test_non_finite_evolution_values_are_refused(kw, field):
    with pytest.raises(ConfigError, match=f"evolution config: {field}"):
        EvolveConfig(pd_file="a.json", i_file="b.json", **kw)


def test_cli_flight_s_inf_exits_2(starts, tmp_path, capsys):
    args = evolve_args(starts, tmp_path / "ev")
    args[args.index("--flight-s") + 1] = "inf"
    refused(args, capsys, "flight_s")
    args = evolve_args(starts, tmp_path / "ev")
    args[args.index("--hold-s") + 2] = "inf"
    refused(args, capsys, "hold_s")
    assert not (tmp_path / "ev").exists()


def test_freeze_pattern_matching_no_block_is_refused_with_the_block_names(starts, tmp_path,
                                                                           capsys):  # fmt: skip
    spec = NetSpec.for_net("pd", "lif", n=6)
    with pytest.raises(ConfigError, match=r"'pd:nonexistent_\*' matches no block.*enc_w"):
        free_mask(spec, "pd", ("pd:nonexistent_*",))
    refused(evolve_args(starts, tmp_path / "ev", "--freeze-blocks", "pd:nonexistent_*"),
            capsys, "frozen_blocks", "nonexistent_", "dec_w")  # fmt: skip
    # The `integrator` alias still fits every hidden type (each has only some of its blocks).
    for hidden in ("lif", "iwta", "rlif", "riwta"):
        assert not free_mask(NetSpec.for_net("i", hidden, n=6), "i", INTEGRATOR_BLOCKS).all()


# -- defect 6: output paths ---------------------------------------------------------------


def test_train_out_that_is_a_file_is_refused_naming_it(made, tmp_path, capsys):
    f = tmp_path / "curve.png"
    f.write_bytes(b"image")
    refused(train_args(made, f), capsys, str(f), "is a file")
    refused(train_args(made, f / "sub"), capsys, str(f / "sub"), "is a file")
    assert f.read_bytes() == b"image"


def test_design_out_in_a_missing_folder_is_refused_naming_it(tmp_path, capsys):
    out = tmp_path / "nonexistent" / "dir" / "x.json"
    refused(["design", "--out", str(out)], capsys, str(out), "does not exist")


def test_dataset_save_onto_a_file_is_refused_naming_it(tmp_path, capsys):
    f = tmp_path / "x.png"
    f.write_bytes(b"image")
    with pytest.raises(ConfigError, match="is a file"):
        tiny_dataset().save(f)
    refused(["dataset", "pd", "--count", "1", "--out", str(f)], capsys, str(f), "is a file")
    refused(["sweep", "--net", "pd", "--hidden", "lif", "--seeds", "1", "--out", str(f)],
            capsys, str(f), "is a file")  # fmt: skip
    assert f.read_bytes() == b"image"


def test_infinite_penalty_is_refused():
    with pytest.raises(ConfigError, match="penalty"):
        TrainConfig(penalty=float("inf"))


@pytest.mark.parametrize(
    "flag, value",
    [("--ridge", "-1"), ("--ridge", "nan"), ("--d-scale", "nan"), ("--d-scale", "inf"),
     ("--p-top", "0"), ("--e-sat", "nan"), ("--p-levels", "0.1,nan"), ("--d-levels", "inf")],
)  # fmt: skip
def test_design_numbers_are_checked_at_the_flag(tmp_path, capsys, flag, value):
    """nan and inf (and a negative ridge) were taken, then refused as a broken output file
    (or, for the ridge, used): argparse now names the flag, exit 2, nothing written."""
    out = tmp_path / "d.json"
    assert main(["design", "--out", str(out), f"{flag}={value}"]) == 2
    assert f"argument {flag}: " in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, words",
    [
        (["dataset", "pd", "--seed", "-1"], "dataset: seed: must be >= 0, got -1"),
        (["train", "--net", "pd", "--hidden", "lif", "--seed", "-1", "--generations", "1"],
         "training config: seed: invalid value -1"),
        (["train", "--net", "pd", "--hidden", "lif", "--data-seed", "-1", "--generations", "1"],
         "dataset: seed: must be >= 0, got -1"),
        (["evolve", "--seed", "-1", "--generations", "1", "--popsize", "4", "--blimps", "1",
          "--test-flights", "1", "--flight-s", "20"], "evolution config: seed: invalid value -1"),
        (["sweep", "--seeds", "0"], "--seeds: must be >= 1, got 0"),
    ],
)  # fmt: skip
def test_a_negative_seed_or_an_empty_sweep_is_one_line_and_nothing_written(tmp_path, capsys,
                                                                           argv, words):
    """A negative seed reached numpy's SeedSequence: a traceback, exit 1, and for train an
    empty output folder; ``sweep --seeds 0`` started Ray, ran nothing and exited 0."""
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err and "Traceback" not in err, err
    assert not out.exists()
