"""``blimp-snn dataset from-mcap``: recorded flights become PD training sets that train as is."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy")  # the synthetic flights are written with rclpy's serializer

from flight_files import pid_flight, write_flight

from blimp_snn_core.dataset import Dataset, targets
from blimp_snn_ros.cli import main


def test_flights_become_a_dataset_that_trains_without_conversion(tmp_path, capsys):
    runs = [write_flight(tmp_path / f"f{k}.mcap", pid_flight(k, 150.0)) for k in range(3)]
    out = tmp_path / "data"
    assert main(["dataset", "from-mcap", *map(str, runs), "--out", str(out)]) == 0
    ds = Dataset.load(out)
    assert ds.kind == "pd" and ds.dt == pytest.approx(0.1)
    assert {s.info["path"] for s in ds.test} == {str(runs[-1])}  # the last flight is the test
    assert {s.info["path"] for s in ds.train} == {str(r) for r in runs[:2]}
    assert [s.error.size for s in ds.train] == [1150, 350, 1150, 350]  # 115 s, then the rest
    e = np.concatenate([s.error for s in ds.train[:2]])
    np.testing.assert_allclose(e, pid_flight(0, 150.0).error, atol=1e-12)
    np.testing.assert_allclose(ds.test[0].target, targets("pd", ds.test[0].error))
    capsys.readouterr()
    rc = main(["train", "--net", "pd", "--hidden", "lif", "--data", str(out), "--generations",
               "3", "--popsize", "6", "--test-every", "1", "--quiet", "--out", str(tmp_path / "t")])
    assert rc == 0 and (tmp_path / "t" / "snn_pd_lif.json").exists()
    assert "best test loss" in capsys.readouterr().out


def test_one_flight_holds_out_its_end_and_lidar_error_is_the_fallback(tmp_path):
    spec = pid_flight(5, 200.0)
    spec.error = None  # a recording without controller/error: setpoint - range
    run = write_flight(tmp_path / "f.mcap", spec, true_altitude=False)
    assert main(["dataset", "from-mcap", str(run), "--out", str(tmp_path / "d"),
                 "--test-fraction", "0.25", "--kind", "i"]) == 0  # fmt: skip
    ds = Dataset.load(tmp_path / "d")
    assert ds.kind == "i" and ds.meta["split"] == "last 25% of the flight"
    assert ds.test[0].error.size == 500 and sum(s.error.size for s in ds.train) == 1500
    assert ds.test[0].info["error"] == "altitude_setpoint - range"
    np.testing.assert_allclose(ds.test[0].error, pid_flight(5, 200.0).error[-500:], atol=1e-6)


def test_bad_from_mcap_requests_name_the_problem(tmp_path, capsys):
    assert main(["dataset", "from-mcap", "--out", str(tmp_path / "d")]) == 2
    assert "at least one recorded flight" in capsys.readouterr().err
    assert main(["dataset", "pd", str(tmp_path / "x.mcap"), "--out", str(tmp_path / "d")]) == 2
    assert "dataset from-mcap" in capsys.readouterr().err
    short = write_flight(tmp_path / "short.mcap", pid_flight(0, 15.0))
    assert main(["dataset", "from-mcap", str(short), "--out", str(tmp_path / "d")]) == 2
    assert "0 training" in capsys.readouterr().err


def _flight_with(cmd_t, cmd_v, err_t):
    from pathlib import Path

    from blimp_snn_core.records.flights import COMMAND, ERROR, Flight, Signal

    t = np.asarray(err_t, float)
    sig = {COMMAND: Signal(np.asarray(cmd_t, float), np.asarray(cmd_v, float)),
           ERROR: Signal(t, np.zeros(t.size))}  # fmt: skip
    z = np.zeros(t.size)
    return Flight(Path("x.mcap"), t, 0.1, z, z, z, {}, np.array([0]), 0.0, "", "pid", "",
                  "", 0, sig)  # fmt: skip


def test_the_controllers_stop_command_still_pairs_commands_and_errors_in_order():
    err_t = [0.0, 0.1, 0.2]
    f = _flight_with([0.01, 0.11, 0.21, 0.25], [1.0, 2.0, 3.0, 0.0], err_t)  # + the stop's 0 V
    v, how = f.command_at_ticks(np.asarray(err_t), "controller/error")
    assert v.tolist() == [1.0, 2.0, 3.0] and how.startswith("paired in order")
    f = _flight_with([0.01, 0.11, 0.21, 0.25], [1.0, 2.0, 3.0, 0.5], err_t)  # not a stop: 0.5 V
    v, how = f.command_at_ticks(np.asarray(err_t), "controller/error")
    assert how.startswith("nearest")


def test_a_second_flight_in_a_recording_stays_out_of_the_dataset(tmp_path):
    """Two flights in one file (the clock restarted while recording) interleaved into one
    training sequence; the dataset now holds the first flight's errors exactly."""
    alone = write_flight(tmp_path / "alone.mcap", pid_flight(5, 200.0))
    both = write_flight(tmp_path / "both.mcap", pid_flight(5, 200.0), then=pid_flight(6, 80.0))
    for run, out in ((alone, "a"), (both, "b")):
        assert main(["dataset", "from-mcap", str(run), "--out", str(tmp_path / out)]) == 0
    a, b = Dataset.load(tmp_path / "a"), Dataset.load(tmp_path / "b")
    for x, y in zip([*a.train, *a.test], [*b.train, *b.test], strict=True):
        np.testing.assert_array_equal(x.error, y.error)
