"""The blimp-snn console entry point."""

from __future__ import annotations

from blimp_snn_ros.cli import SUBCOMMANDS, main


def test_sim_prints_the_step_metrics_table(capsys):
    assert main(["sim", "--core", "--steps", "0.5,1.0", "--hold", "30", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert "PID on the negative blimp" in out
    assert "overshoot cm" in out and "0.50->1.00" in out
    assert "mean    up" in out


def test_sim_runs_the_pd_on_the_neutral_blimp(capsys):
    assert main(["sim", "--core", "--mode", "pd", "--buoyancy", "neutral", "--hold", "20"]) == 0
    assert "PD on the neutral blimp" in capsys.readouterr().out


def test_bad_argument_gives_exit_2_with_a_message(capsys):
    assert main(["sim", "--core", "--steps", "0.5,high"]) == 2
    assert "comma-separated numbers" in capsys.readouterr().err
    assert main(["sim", "--core", "--mode", "pi"]) == 2
    assert "invalid choice" in capsys.readouterr().err


def test_project_error_prints_one_line_and_exits_2(capsys, tmp_path):
    bad = tmp_path / "blimp.yaml"
    bad.write_text("actuator: {}\n")
    assert main(["sim", "--core", "--params", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(bad) in err and err.startswith("blimp-snn sim: error:")


def test_nonpositive_hold_is_rejected(capsys):
    assert main(["sim", "--core", "--hold", "0"]) == 2
    assert "--hold" in capsys.readouterr().err


def test_subcommands_are_registered_in_one_table():
    assert "sim" in SUBCOMMANDS
    assert main([]) == 2  # no subcommand: argparse usage error


def test_core_refuses_the_modes_only_the_ros_loop_flies(capsys):
    assert main(["sim", "--core", "--mode", "snn_pd"]) == 2
    assert "--core flies pid or pd" in capsys.readouterr().err


def test_core_refuses_an_explicit_snn_mode_and_the_ros_loops_flags(capsys):
    """``--core --mode snn_full --pd-file NET.json`` flew the PID and printed a PID table,
    exit 0 (the core loop took snn_full, the default, for pid); the ROS-only flags were
    dropped unread. Without --mode, --core still flies the PID."""
    assert main(["sim", "--core", "--mode", "snn_full", "--hold", "5"]) == 2
    assert "--core flies pid or pd, not 'snn_full'" in capsys.readouterr().err
    for flags in (["--pd-file", "net.json"], ["--i-file", "i.json"], ["--lockstep"],
                  ["--speed", "30"], ["--out", "runs"], ["--no-record"],
                  ["--domain-id", "7"]):  # fmt: skip
        assert main(["sim", "--core", "--hold", "5", *flags]) == 2, flags
        err = capsys.readouterr().err
        assert err.startswith(f"blimp-snn sim: error: {flags[0]}: for the ROS loop only"), err
    assert main(["sim", "--core", "--hold", "5", "--steps", "0.5,1"]) == 0
    assert "PID on the negative blimp" in capsys.readouterr().out


def test_core_refuses_a_start_outside_the_room(capsys):
    """Without --h0 the first level is the start: 4 m in the 3 m room was clamped to 3 m
    while the table reported "hold 4.00->4.00"."""
    assert main(["sim", "--core", "--steps", "4,1", "--hold", "5"]) == 2
    err = capsys.readouterr().err
    assert "--steps (its first level is the start without --h0): 4 m is outside the room" in err
    assert main(["sim", "--core", "--steps", "1,4", "--hold", "5"]) == 2  # (a later level)
    assert "setpoint 4 m is not inside the room" in capsys.readouterr().err


def test_run_files_after_the_options_are_read_too(tmp_path, capsys):
    """`dataset from-mcap --out D run.mcap` failed: argparse leaves a "*" positional after
    another one empty once an option came between, and called the file unrecognised."""
    from flight_files import pid_flight, write_flight

    run = write_flight(tmp_path / "run.mcap", pid_flight(1, 60.0))
    assert main(["dataset", "from-mcap", "--out", str(tmp_path / "ds"), str(run)]) == 0
    assert (tmp_path / "ds").is_dir()
    assert main(["dataset", "from-mcap", "--out", str(tmp_path / "ds2"), str(run), "--bogus"]) == 2
    assert "unrecognized arguments" in capsys.readouterr().err


def test_a_closed_pipe_ends_quietly(tmp_path):
    """`blimp-snn analyze run.mcap | head -1` ended in a BrokenPipeError traceback."""
    import subprocess
    import sys

    from flight_files import pid_flight, write_flight

    run = write_flight(tmp_path / "run.mcap", pid_flight(2, 30.0))
    code = ("import os, sys\nr, w = os.pipe()\nos.close(r)\nos.dup2(w, 1)\n"
            "from blimp_snn_ros.cli import main\nsys.exit(main(['analyze', sys.argv[1]]))")
    p = subprocess.run([sys.executable, "-c", code, str(run)], capture_output=True, text=True,
                       timeout=120)  # fmt: skip
    assert p.returncode == 141 and "Traceback" not in p.stderr, p.stderr


BLOCKER = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in ("torch", "numba", "evotorch", "ray", "matplotlib"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, Block())
from blimp_snn_ros.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _without_training_packages(tmp_path, *argv):
    """The onboard set: torch, numba, evotorch, ray and matplotlib not installed."""
    import subprocess
    import sys

    script = tmp_path / "blocked.py"
    script.write_text(BLOCKER)
    return subprocess.run([sys.executable, str(script), *argv], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)  # fmt: skip


def test_design_needs_no_torch(tmp_path):
    """``blimp-snn design`` computed the net in numpy, then died importing torch for a
    table of names, and wrote nothing."""
    p = _without_training_packages(tmp_path, "design", "--out", str(tmp_path / "pd.json"))
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "pd.json").is_file()


def test_a_missing_training_package_is_one_line(tmp_path):
    """`train` in the onboard set ended in a ModuleNotFoundError traceback."""
    p = _without_training_packages(tmp_path, "train", "--net", "pd", "--hidden", "lif",
                                   "--data", str(tmp_path), "--out", str(tmp_path / "t"))
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert "needs the Python package torch (training)" in p.stderr
