"""``blimp-snn sim`` over ROS: bad arguments are refused before any node starts, naming
the flag, and a run refused at start keeps the last recording."""

from __future__ import annotations

import itertools
import math
import os
import time

import pytest

pytest.importorskip("rclpy")

from blimp_snn_core.errors import ConfigError
from blimp_snn_core.resources import param_file
from blimp_snn_ros.graph import loop

BAD = [
    ({"hold": math.nan}, "--hold"),
    ({"hold": 0.01}, "--hold"),
    ({"hold": math.inf}, "--hold"),
    ({"steps": [50.0]}, "--steps"),
    ({"steps": [0.5, math.nan]}, "--steps"),
    ({"steps": [-1.0]}, "--steps"),
    ({"seed": -1}, "--seed"),
    ({"domain_id": -1}, "--domain-id"),
    ({"domain_id": 999}, "--domain-id"),
    ({"h0": -1.0}, "--h0"),
    ({"h0": math.nan}, "--h0"),
    ({"h0": 50.0}, "--h0"),  # (above the room's ceiling: the sim node clamped it silently)
    ({"steps": [4.0, 1.0]}, "--steps"),  # (the start without --h0, above the 3 m ceiling)
    ({"steps": [0.5, 3.5]}, "--steps"),  # (a later level above the ceiling: it flew, exit 0)
    ({"steps": [0.5, 3.0]}, "--steps"),  # (at the ceiling: pinned, and the table read healthy)
    ({"buoyancy": "heavy"}, str(param_file("blimp.yaml"))),  # (a preset it does not have)
    ({"hold": 1e9}, "--hold"),
    ({"speed": math.nan}, "--speed"),
    ({"signal": "measured"}, "--signal"),
    ({"params": "/nonexistent/blimp.yaml"}, "--params"),
]


def _args(tmp_path, **over):
    import argparse

    p = argparse.ArgumentParser()
    loop.add_arguments(p)
    args = p.parse_args(["--out", str(tmp_path / "out"), "--hold", "1"])
    for k, v in over.items():
        setattr(args, k, v)
    return args


@pytest.mark.parametrize("over, flag", BAD)
def test_a_bad_argument_is_refused_before_any_node_starts(tmp_path, over, flag):
    t0 = time.monotonic()
    with pytest.raises(ConfigError) as err:
        loop.run(_args(tmp_path, **over))
    assert str(err.value).startswith(flag), str(err.value)
    assert time.monotonic() - t0 < 5.0  # (no graph was started)
    assert not (tmp_path / "out" / "sim.log").exists()


def test_an_out_that_is_a_file_is_refused_naming_it(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    args = _args(tmp_path)
    args.out = str(f)
    with pytest.raises(ConfigError, match=r"^--out: .*a_file: cannot use it"):
        loop.run(args)
    assert f.read_text() == "x"


@pytest.mark.slow
def test_a_run_refused_at_start_keeps_the_last_recording(tmp_path):
    """A net file the controller refuses (it starts, then exits 2): the last run's
    sim_pid.mcap stays as it was and no half recording is left (it was deleted first)."""
    out = tmp_path / "out"
    out.mkdir()
    last = out / "sim_pid.mcap"
    last.write_bytes(b"the last run's recording")
    bad = tmp_path / "empty.json"
    bad.write_text("")
    args = _args(tmp_path, mode="pid", pd_file=str(bad),
                 domain_id=100 + (os.getpid() + 11) % 100)  # fmt: skip
    with pytest.raises(ConfigError, match="controller"):
        loop.run(args)
    assert last.read_bytes() == b"the last run's recording"
    assert not (out / ".sim_pid.recording.mcap").exists()


def test_paths_reach_the_nodes_whole_whatever_they_hold(tmp_path):
    """rcl parses a -p value as YAML: a plain 'a #b' or 'a: b' in a path was cut or broke;
    the values are double-quoted, and read back as the path."""
    from blimp_snn_ros import rcl_yaml

    odd = str(tmp_path / "a #b: c.json")
    cmds = loop.node_commands(mode="pid", pd_file=odd, i_file=odd, levels=[0.5], hold_s=1.0,
                              speed=1.0, buoyancy="negative", seed=0, h0=0.5,
                              mcap=tmp_path / "x #y.mcap", params_file=odd)  # fmt: skip
    values = {}
    for argv in cmds.values():
        for a, b in itertools.pairwise(argv):
            if a == "-p" and b.split(":=")[0] in ("pd_file", "i_file", "path", "params_file"):
                name, _, text = b.partition(":=")
                values[name] = rcl_yaml.load(text)
    assert values == {"pd_file": odd, "i_file": odd, "params_file": odd,
                      "path": str(tmp_path / "x #y.mcap")}  # fmt: skip


def test_a_percent_sign_in_the_out_folder_reaches_the_recorder_literally(tmp_path):
    """The recorder fills strftime fields in its path: --out 'runs/r%d' made it write
    to runs/r17/..., never renamed, and the run reported no recording."""
    import time

    from blimp_snn_ros import rcl_yaml

    mcap = tmp_path / "r%d 50%" / ".sim_pid.recording.mcap"
    cmds = loop.node_commands(mode="pid", pd_file="", i_file="", levels=[0.5], hold_s=1.0,
                              speed=1.0, buoyancy="negative", seed=0, h0=0.5, mcap=mcap)
    (path,) = [b.partition(":=")[2] for a, b in itertools.pairwise(cmds["recorder"])
               if a == "-p" and b.startswith("path:=")]  # fmt: skip
    assert time.strftime(rcl_yaml.load(path)) == str(mcap)


def _motor_params(cmds) -> dict:
    from blimp_snn_ros import rcl_yaml

    return {b.partition(":=")[0]: rcl_yaml.load(b.partition(":=")[2])
            for a, b in itertools.pairwise(cmds["motor"]) if a == "-p"}  # fmt: skip


def test_the_motor_node_flies_the_blimp_files_servo_deadzone_and_saturation(tmp_path):
    """The sim node read --params, the motor node only its own file: a 3 s servo in the
    user's blimp flew the shipped 0.5 s one over ROS (28.5 cm down-step overshoot; 50 cm with
    --core), with no word."""
    import yaml

    from blimp_snn_core.plants import load_blimp_params
    from blimp_snn_core.resources import param_file

    doc = yaml.safe_load(param_file("blimp.yaml").read_text())
    doc["actuator"].update(servo_reversal_time_s=3.0, deadzone_v=0.4, u_max_v=3.0)
    mine = tmp_path / "slow_servo.yaml"
    mine.write_text(yaml.safe_dump(doc))
    act = load_blimp_params(mine).actuator
    cmds = loop.node_commands(mode="pid", pd_file="", i_file="", levels=[0.5], hold_s=1.0,
                              speed=1.0, buoyancy=None, seed=0, h0=0.5, mcap=None,
                              params_file=str(mine), actuator=act)  # fmt: skip
    got = _motor_params(cmds)
    assert (got["servo_reversal_time_s"], got["deadzone_v"], got["u_max_v"]) == (3.0, 0.4, 3.0)
    assert not [a for a in cmds["sim"] if a.startswith("buoyancy:=")]  # (the file's default)


def test_the_blimp_files_buoyancy_default_is_flown(tmp_path, capsys):
    """--buoyancy defaulted to 'negative', so a file whose default is another preset flew
    -5 g, and a file with only its own preset was refused for 'negative'."""
    import yaml

    from blimp_snn_core.resources import param_file
    from blimp_snn_ros.cli import main

    doc = yaml.safe_load(param_file("blimp.yaml").read_text())
    doc["buoyancy"] = {"default": "heavy", "presets": {"heavy": {"net_buoyancy_g": -15.0}}}
    mine = tmp_path / "heavy.yaml"
    mine.write_text(yaml.safe_dump(doc))
    assert main(["sim", "--core", "--params", str(mine), "--hold", "5", "--steps", "0.5"]) == 0
    assert "PID on the heavy blimp" in capsys.readouterr().out


@pytest.mark.parametrize("steps", ["0.5,3.5", "0.5,3.0", "0.5,-0.5", "0.5,15"])
def test_core_refuses_a_setpoint_outside_the_room(steps, capsys):
    from blimp_snn_ros.cli import main

    assert main(["sim", "--core", "--steps", steps, "--hold", "5"]) == 2
    assert "is not inside the room" in capsys.readouterr().err


def test_a_deadzone_at_or_above_the_saturation_is_refused(tmp_path):
    """deadzone_v >= u_max_v was taken: the blimp never flew, and the table read 0 %
    overshoot with a 50 cm steady-state error."""
    import yaml

    from blimp_snn_core.plants import load_blimp_params
    from blimp_snn_core.resources import param_file

    doc = yaml.safe_load(param_file("blimp.yaml").read_text())
    doc["actuator"].update(deadzone_v=3.3, u_max_v=3.3)
    mine = tmp_path / "dead.yaml"
    mine.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError, match=r"actuator.deadzone_v: 3.3 must be below u_max_v"):
        load_blimp_params(mine)
