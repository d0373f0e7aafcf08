"""Bad input to the core never crashes: each gives the project's error naming file and field.

One test per confirmed defect: non-UTF-8 and oddly keyed YAML, integers beyond the float range,
deeply nested JSON, non-finite or huge schedule holds, the ``sim --core``, ``dataset
from-mcap`` and ``analyze`` options that let NaN through, unwritable output paths, and motor
efforts that overflowed the thrust law.
"""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import pytest

from blimp_snn_core.errors import ConfigError, ControllerFileError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import load_pid_gains
from blimp_snn_core.plants.actuator import Actuator, Rotor
from blimp_snn_core.plants.params import load_blimp_params
from blimp_snn_core.records.scenario import load_scenario
from blimp_snn_core.resources import param_file
from blimp_snn_core.schedule import MAX_HOLD_S, random_schedule, step_schedule
from blimp_snn_ros.cli import main

HUGE = "9" * 401
"""A YAML/JSON integer beyond the float range (float(HUGE) raises OverflowError)."""
LOADERS = {"pid.yaml": load_pid_gains, "blimp.yaml": load_blimp_params,
           "scenario.yaml": load_scenario}  # fmt: skip


def shipped(tmp_path: Path, name: str) -> Path:
    """A copy of a shipped parameter file, to corrupt."""
    return Path(shutil.copy(param_file(name), tmp_path / name))


def cli(capsys, *argv: object) -> tuple[int, str]:
    """Run ``blimp-snn`` in process: (exit code, stderr)."""
    rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err


# --- 1. YAML that is not UTF-8 text; keys of mixed types --------------------------------------


@pytest.mark.parametrize("name", sorted(LOADERS))
@pytest.mark.parametrize("corrupt", ["png", "latin1_comment"])
def test_yaml_that_is_not_utf8_names_the_file(tmp_path, name, corrupt):
    path = shipped(tmp_path, name)
    if corrupt == "png":
        path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(24))
    else:
        path.write_bytes(path.read_bytes() + "# tolerance ±0.1\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=re.escape(f"{path}: not UTF-8 text")):
        LOADERS[name](path)


def test_pid_yaml_with_mixed_key_types_names_the_unknown_key(tmp_path):
    path = shipped(tmp_path, "pid.yaml")
    path.write_text(path.read_text() + "1: 2\nfoo: 3\n")
    with pytest.raises(ConfigError, match=re.escape(f"{path}: 1: unknown field")):
        load_pid_gains(path)


@pytest.mark.parametrize("text", ["kp: " + "9" * 5000 + "\n", "kp: " + "[" * 100000 + "\n"])
def test_yaml_too_long_an_integer_or_too_deep_is_not_valid_yaml(tmp_path, text):
    path = tmp_path / "pid.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(f"{path}: not valid YAML")):
        load_pid_gains(path)


def test_a_yaml_syntax_error_is_one_line_with_where(tmp_path):
    """PyYAML's message spans lines (the quoted line and a caret); a node's error is one."""
    path = tmp_path / "pid.yaml"
    path.write_text("kp: [1, 2\nki: 3\n")
    with pytest.raises(ConfigError) as err:
        load_pid_gains(path)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{path}: not valid YAML (")
    assert "at line 2, column" in msg


def test_blimp_yaml_preset_name_that_is_a_list_is_refused(tmp_path):
    path = shipped(tmp_path, "blimp.yaml")
    path.write_text(re.sub(r"default: \w+", "default: [1]", path.read_text(), count=1))
    with pytest.raises(ConfigError, match=re.escape(f"{path}: buoyancy.default: unknown preset")):
        load_blimp_params(path)


# --- 2. Integers beyond the float range; deeply nested JSON -----------------------------------


@pytest.mark.parametrize(
    ("name", "pattern", "field", "problem"),
    [
        ("pid.yaml", r"kp: [0-9.]+", "kp", "must be a finite number"),
        ("blimp.yaml", r"thrust_max_n: [0-9.]+", "actuator.thrust_max_n",
         "must be a finite number"),
        ("scenario.yaml", r"hold_s: [0-9.]+", "setpoint.hold_s", "must be a number > 0.1"),
    ],
)  # fmt: skip
def test_huge_integer_in_yaml_is_not_a_finite_number(tmp_path, name, pattern, field, problem):
    path = shipped(tmp_path, name)
    text, n = re.subn(pattern, f"{field.rsplit('.', 1)[-1]}: {HUGE}", path.read_text(), count=1)
    assert n == 1
    path.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(f"{path}: {field}: {problem}")) as info:
        LOADERS[name](path)
    assert len(str(info.value)) < 200  # the 401 digits are shortened, not printed


def _first_leaf(a: list) -> list:
    return _first_leaf(a[0]) if isinstance(a[0], list) else a


@pytest.mark.parametrize(
    ("where", "field", "problem"),
    [
        ("dt", "dt", "must be a finite number of seconds > 0"),
        ("param", "parameters.enc_w", "must be an array of finite numbers"),
        ("bound", "spec.bounds.enc_w", "must be [low, high] of finite numbers"),
    ],
)
def test_huge_integer_in_a_net_file_is_not_a_finite_number(tmp_path, where, field, problem):
    doc = json.loads(param_file("snn_pd_lif.json").read_text())
    if where == "dt":
        doc["dt"] = int(HUGE)
    elif where == "param":
        _first_leaf(doc["parameters"]["enc_w"])[0] = int(HUGE)
    else:
        doc["spec"]["bounds"]["enc_w"] = [-2.0, int(HUGE)]
    path = tmp_path / "net.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ControllerFileError, match=re.escape(f"{path}: {field}: {problem}")):
        ControllerFile.load(path)


def test_deeply_nested_json_net_file_names_the_file(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ControllerFileError, match=re.escape(f"{path}: not valid JSON")):
        ControllerFile.load(path)


def test_net_file_that_is_not_utf8_names_the_file(tmp_path):
    path = tmp_path / "net.json"
    path.write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(ControllerFileError, match=re.escape(f"{path}: not UTF-8 text")):
        ControllerFile.load(path)


# --- 3. Schedule holds and levels; sim --core options ---------------------------------------


@pytest.mark.parametrize("hold", [math.nan, math.inf, -math.inf, 1e13, MAX_HOLD_S * 1.01])
def test_schedule_refuses_non_finite_or_huge_holds(hold):
    with pytest.raises(ConfigError, match=r"schedule: hold_s: each hold must be a number in"):
        step_schedule([0.5, 1.0], hold)
    with pytest.raises(ConfigError, match=r"schedule: hold_s"):
        step_schedule([0.5, 1.0], [10.0, hold])


@pytest.mark.parametrize("level", [math.nan, math.inf])
def test_schedule_refuses_non_finite_levels(level):
    with pytest.raises(ConfigError, match=r"schedule: levels: heights must be finite"):
        step_schedule([0.5, level], 10.0)


@pytest.mark.parametrize("dt", [math.nan, math.inf, 0.0])
def test_schedule_refuses_a_bad_period(dt):
    with pytest.raises(ConfigError, match=r"schedule: dt: must be a finite number > 0"):
        step_schedule([0.5], 10.0, dt=dt)


@pytest.mark.parametrize("duration", [math.nan, math.inf])
def test_random_schedule_refuses_a_non_finite_duration(duration):
    with pytest.raises(ConfigError, match=r"schedule: hold_range_s"):
        random_schedule(duration, seed=1)


def test_schedule_refuses_more_ticks_than_fit_in_memory():
    with pytest.raises(ConfigError, match=r"schedule: hold_s: .* ticks"):
        step_schedule([0.5] * 200, MAX_HOLD_S, dt=0.1)


def test_schedule_at_the_longest_hold_is_still_built():
    assert step_schedule([0.5], MAX_HOLD_S, dt=10.0).n == 100_000


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--hold", "nan"], "--hold"),
        (["--hold", "inf"], "--hold"),
        (["--hold", "1e13"], "--hold"),
        (["--h0", "nan"], "--h0"),
        (["--h0", "-1"], "--h0"),
        (["--h0", "inf"], "--h0"),
        (["--seed", "-1"], "--seed"),
    ],
)
def test_sim_core_refuses_bad_options_with_exit_2(capsys, argv, flag):
    rc, err = cli(capsys, "sim", "--core", *argv)
    assert rc == 2
    assert err.strip().count("\n") == 0 and f"error: {flag}:" in err and "Traceback" not in err


# --- 4, 5. dataset from-mcap --segment; analyze --band and output paths ---------------------


@pytest.fixture
def flight(tmp_path) -> Path:
    """A short recorded PID flight (MCAP), written with rclpy's serializer."""
    pytest.importorskip("rclpy")
    from flight_files import pid_flight, write_flight

    return write_flight(tmp_path / "run.mcap", pid_flight(1, 150.0))


@pytest.mark.parametrize("segment", ["nan", "inf", "-inf"])
def test_dataset_from_mcap_refuses_a_non_finite_segment(capsys, tmp_path, flight, segment):
    out = tmp_path / "data"
    rc, err = cli(capsys, "dataset", "from-mcap", flight, f"--segment={segment}", "--out", out)
    assert rc == 2 and "error: --segment:" in err and "must be a finite number" in err
    assert not out.exists()


@pytest.mark.parametrize("band", ["nan", "inf", "-1", "0"])
def test_analyze_refuses_a_band_that_is_not_a_finite_positive_number(capsys, flight, band):
    rc, err = cli(capsys, "analyze", flight, "--band", band)
    assert rc == 2 and "error: --band: must be a finite number > 0 m" in err


@pytest.mark.parametrize("evaluate", [[], ["--evaluate", "pid"]])
def test_analyze_json_to_a_directory_names_the_path(capsys, tmp_path, flight, evaluate):
    rc, err = cli(capsys, "analyze", flight, *evaluate, "--json", tmp_path,
                  "--plot", tmp_path / "p.png")  # fmt: skip
    assert rc == 2 and f"error: --json {tmp_path}: cannot write" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("evaluate", [[], ["--evaluate", "pid"]])
def test_analyze_plot_below_a_file_names_the_path(capsys, tmp_path, flight, evaluate):
    blocker = tmp_path / "existing.png"
    blocker.write_bytes(b"not a folder")
    png = blocker / "x.png"
    rc, err = cli(capsys, "analyze", flight, *evaluate, "--plot", png)
    assert rc == 2 and f"error: --plot {png}: cannot write" in err
    assert blocker.read_bytes() == b"not a folder"


# --- 6. Saving a net where it cannot go -------------------------------------------------------


def test_net_save_to_a_missing_folder_names_the_path(tmp_path):
    cf = ControllerFile.load(param_file("snn_pd_lif.json"))
    target = tmp_path / "no" / "such" / "net.json"
    with pytest.raises(ControllerFileError, match=re.escape(f"{target}: cannot write")):
        cf.save(target)


def test_net_save_over_a_directory_leaves_no_temporary_file(tmp_path):
    cf = ControllerFile.load(param_file("snn_pd_lif.json"))
    target = tmp_path / "net.json"
    target.mkdir()
    with pytest.raises(ControllerFileError, match=re.escape(f"{target}: cannot write")):
        cf.save(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["net.json"]


# --- 7. Motor efforts beyond the actuator's range -------------------------------------------


@pytest.mark.parametrize("volts", [1e300, math.inf, 1e6])
def test_rotor_saturates_a_huge_motor_effort(volts):
    rotor = Rotor(load_blimp_params(None).actuator)
    p = rotor.params
    for _ in range(50):
        thrust = rotor.step(volts, 0.0, 0.1)
    assert thrust == pytest.approx(p.thrust_max_n)
    assert rotor.motor_v == pytest.approx(p.u_max_v)
    assert rotor.step(volts, 180.0, 0.1) == pytest.approx(-p.thrust_max_n)


def test_rotor_effort_inside_the_range_is_unchanged():
    p = load_blimp_params(None).actuator
    rotor = Rotor(p)
    for _ in range(200):
        thrust = rotor.step(p.u_max_v / 2, 0.0, 0.1)
    assert thrust == pytest.approx(p.thrust_max_n * 0.5**p.thrust_exponent)


def test_rotor_takes_a_nan_effort_as_0_v_and_recovers():
    p = load_blimp_params(None).actuator
    rotor = Rotor(p)
    for _ in range(100):
        rotor.step(p.u_max_v, 0.0, 0.1)
    spun_up = rotor.motor_v
    thrust = rotor.step(math.nan, 0.0, 0.1)
    assert math.isfinite(thrust) and math.isfinite(rotor.motor_v)
    assert 0.0 < rotor.motor_v < spun_up  # spinning down toward 0 V through the lag
    assert rotor.step(math.nan, math.nan, 0.1) == 0.0  # no servo end: no vertical thrust
    for _ in range(200):
        thrust = rotor.step(p.u_max_v / 2, 0.0, 0.1)
    assert thrust == pytest.approx(p.thrust_max_n * 0.5**p.thrust_exponent)


@pytest.mark.parametrize("u", [1e300, -1e300, math.inf, -math.inf])
def test_actuator_saturates_a_huge_command(u):
    act = Actuator()
    for _ in range(200):
        thrust = act.step(u, 0.1)
    assert abs(thrust) == pytest.approx(act.params.thrust_max_n)
    assert math.copysign(1.0, thrust) == math.copysign(1.0, u)


def test_actuator_nan_command_is_no_thrust_and_keeps_the_servo_target():
    """As documented: a NaN command fails the deadzone test (no thrust, target unchanged)."""
    act = Actuator()
    for _ in range(100):
        act.step(-2.0, 0.1)
    assert act.target_direction == -1
    for _ in range(100):
        thrust = act.step(math.nan, 0.1)
    assert thrust == pytest.approx(0.0, abs=1e-9) and act.motor_v == pytest.approx(0.0, abs=1e-6)
    assert act.target_direction == -1 and not act.turning


# --- 7. Figure paths matplotlib cannot write, refused before the work ------------------------


@pytest.mark.parametrize("command", ["analyze", "validate", "inspect"])
def test_a_plot_with_an_extension_matplotlib_has_no_writer_for_is_refused_first(
        capsys, tmp_path, flight, command):  # fmt: skip
    png = tmp_path / "figure.bogus"
    argv = {"analyze": [flight], "validate": ["--default-only", "--seeds", "1"],
            "inspect": [param_file("snn_full_pd_lif.json")]}[command]  # fmt: skip
    rc = main([command, *map(str, argv), "--plot", str(png)])
    got = capsys.readouterr()
    assert rc == 2 and f"error: --plot {png}: not a figure file matplotlib writes" in got.err
    assert ".png" in got.err and "Traceback" not in got.err and not png.exists()
    assert got.out == ""  # refused before any flight, run or report was computed


@pytest.mark.parametrize("command", ["validate", "inspect"])
def test_a_plot_path_that_is_a_folder_is_refused_first(capsys, tmp_path, command):
    folder = tmp_path / "a.png"
    folder.mkdir()
    argv = {"validate": ["--default-only", "--seeds", "1"],
            "inspect": [param_file("snn_full_pd_lif.json")]}[command]  # fmt: skip
    rc, err = cli(capsys, command, *argv, "--plot", folder)
    assert rc == 2 and f"error: --plot {folder}: cannot write: it is a folder" in err


def test_inspect_plot_into_a_missing_folder_is_refused_before_the_report(capsys, tmp_path):
    png = tmp_path / "missing" / "x.png"
    rc = main(["inspect", str(param_file("snn_full_pd_lif.json")), "--plot", str(png)])
    got = capsys.readouterr()
    assert rc == 2 and "cannot write: its folder" in got.err and "missing" in got.err
    assert "Held error" not in got.out  # refused before the report was computed


def test_analyze_creates_a_missing_plot_folder_as_it_always_did(capsys, tmp_path, flight):
    png = tmp_path / "new" / "deeper" / "p.png"
    assert main(["analyze", str(flight), "--plot", str(png)]) == 0
    assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG"


def test_a_plot_path_without_an_extension_is_written_as_png(tmp_path):
    from blimp_snn_core.inputs import check_plot_path

    check_plot_path("--plot", tmp_path / "figure")  # matplotlib's savefig.format: png
    with pytest.raises(ConfigError, match="not a figure file"):
        check_plot_path("--plot", tmp_path / "figure.docx")


# --- numbers with an exponent, as rcl reads them ------------------------------------------------


@pytest.mark.parametrize("text, value", [("2e-3", 0.002), ("2E-3", 0.002), ("0.2e-2", 0.002),
                                         ("20e-4", 0.002)])  # fmt: skip
def test_a_number_with_an_exponent_is_a_number_in_every_yaml_file(tmp_path, text, value):
    """``2e-3`` was refused as "must be a finite number, got '2e-3'" (PyYAML's YAML 1.1
    rules want a dot and a signed exponent), while rcl reads it as a float in a params
    file: the blimp, gains and schedule files now read it as rcl does."""
    from blimp_snn_ros.nodes.setpoint import load_schedule_file

    blimp = shipped(tmp_path, "blimp.yaml")
    blimp.write_text(blimp.read_text().replace("air_current_sigma_n: 0.002 ",
                                               f"air_current_sigma_n: {text} "))  # fmt: skip
    assert f"air_current_sigma_n: {text} " in blimp.read_text()
    assert load_blimp_params(blimp).dynamics.air_current_sigma_n == value
    pid = shipped(tmp_path, "pid.yaml")
    pid.write_text(pid.read_text().replace("dt_s: 0.1 ", "dt_s: 1e-1 "))
    assert "dt_s: 1e-1 " in pid.read_text() and load_pid_gains(pid).dt == 0.1
    sched = tmp_path / "s.yaml"
    sched.write_text("steps:\n  - {altitude_m: 5e-1, hold_s: 3e1}\n"
                     "  - {altitude_m: 1, hold_s: 2E1}\n")
    schedule = load_schedule_file(str(sched))
    assert list(schedule.levels) == [0.5, 1.0] and schedule.duration_s == pytest.approx(50.0)


def test_file_reads_are_bounded_and_name_what_is_not_a_file(tmp_path, monkeypatch):
    """``/dev/zero`` named as a file would fill the memory; a folder gave "Is a directory";
    a pipe (``--params <(...)``) stays readable on a command line, and is refused where a
    running node reads (``regular_only``)."""
    import os

    from blimp_snn_core import inputs

    monkeypatch.setattr(inputs, "MAX_INPUT_BYTES", 1000)
    with pytest.raises(OSError, match=r"too large \(1001 bytes or more; at most 1000\)"):
        inputs.read_file_bytes("/dev/zero")
    with pytest.raises(OSError, match=r"not a regular file \(a device\)"):
        inputs.read_file_bytes("/dev/zero", regular_only=True)
    with pytest.raises(OSError, match=r"not a regular file \(a folder\)"):
        inputs.read_file_bytes(tmp_path)
    big = tmp_path / "big.yaml"
    big.write_text("x: 1\n" * 300)
    with pytest.raises(ConfigError, match="too large"):
        inputs.read_yaml(big)
    r, w = os.pipe()
    os.write(w, b"mass_kg: 0.5\n")
    os.close(w)
    try:
        assert inputs.read_yaml(Path(f"/dev/fd/{r}")) == {"mass_kg": 0.5}
    finally:
        os.close(r)
    assert inputs.check_regular_file(tmp_path) == "not a regular file (a folder)"
    assert inputs.check_regular_file(big) is None
    assert inputs.check_regular_file(tmp_path / "absent") is None  # (the loader says so)


def test_a_key_given_twice_in_a_yaml_file_is_refused_naming_it(tmp_path):
    """PyYAML keeps the last of two equal keys without a word: a blimp file with
    ``mass_kg`` twice flew the second."""
    from blimp_snn_core.plants import load_blimp_params
    from blimp_snn_core.resources import param_file

    text = param_file("blimp.yaml").read_text()
    bad = tmp_path / "dup.yaml"
    bad.write_text(text.replace("  mass_kg: 0.25", "  mass_kg: 0.25\n  mass_kg: 0.5", 1))
    assert bad.read_text() != text
    with pytest.raises(ConfigError, match=r"dup.yaml: not valid YAML \(.*duplicate key 'mass_kg'"):
        load_blimp_params(bad)


@pytest.mark.parametrize("argv, words", [
    (["--cases", "default,default"], "'default' is named twice"),
    (["--default-only", "--modes", "pid,pid"], "'pid' is named twice"),
    (["--default-only", "--jobs", "0"], "need at least 1 worker"),
])  # fmt: skip
def test_validate_refuses_a_case_or_mode_named_twice_and_no_workers(argv, words, capsys):
    """``--cases default,default`` flew the case twice and counted 2/2; ``--jobs 0`` ran
    serially without a word."""
    from blimp_snn_ros.cli import main

    assert main(["validate", "--seeds", "1", *argv]) == 2
    assert words in capsys.readouterr().err


def test_yaml_merge_keys_still_read_and_may_be_overridden(tmp_path):
    """The duplicate-key check first refused every ``<<: *anchor`` (no constructor for the
    merge tag); a merged key overridden beside it is no duplicate."""
    from blimp_snn_core.inputs import read_yaml

    f = tmp_path / "merge.yaml"
    f.write_text("base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  y: 3\n")
    assert read_yaml(f) == {"base": {"x": 1, "y": 2}, "other": {"x": 1, "y": 3}}
    f.write_text("base: &b {x: 1}\nother:\n  <<: *b\n  y: 3\n  y: 4\n")
    with pytest.raises(ConfigError, match="duplicate key 'y'"):
        read_yaml(f)
