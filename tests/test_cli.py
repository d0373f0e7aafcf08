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
