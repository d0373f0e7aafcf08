"""Params files and -p values are checked against the declared types before a node starts.

rcl layers ``--params-file`` files per key and drops a shadowed value of the wrong type
without a word, so ``stale_timeout_s: fast`` after params/controller.yaml used to fly with
0.25 s. Also: the controller's net files are checked whenever set; the servo reversal time
has one definition (params/blimp.yaml).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

import yaml  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from ros_harness import DOMAIN_ID, Harness  # noqa: E402
from test_onboard import write_net  # noqa: E402

from blimp_snn_core.errors import ConfigError, ControllerFileError  # noqa: E402
from blimp_snn_core.plants import default_blimp_params  # noqa: E402
from blimp_snn_core.resources import param_file  # noqa: E402
from blimp_snn_ros.common import (  # noqa: E402
    check_param_args,
    missed_sections,
    param_sources,
    stray_args,
)
from blimp_snn_ros.nodes.controller import ControllerNode  # noqa: E402
from blimp_snn_ros.nodes.motor import MotorNode  # noqa: E402

NODES = ("lidar", "controller", "motor", "sim", "setpoint", "recorder")
CONTROLLER_YAML = str(param_file("controller.yaml"))


def write(path: Path, doc: dict) -> str:
    path.write_text(yaml.safe_dump(doc))
    return str(path)


def section(node: str, **params) -> dict:
    return {node: {"ros__parameters": params}}


def test_param_sources_reads_files_and_p_values_in_order(tmp_path):
    nested = write(tmp_path / "n.yaml", {"ns": {"controller": {"ros__parameters": {
        "a": {"b": 1}}}}, "/**": {"ros__parameters": {"use_sim_time": True}}})  # fmt: skip
    argv = ["controller", "--ros-args", "-r", "__ns:=/x", "--params-file", nested,
            "-p", "mode:=pd", "--log-level", "debug", "--", "-p", "not:=ros"]  # fmt: skip
    assert param_sources(argv) == [
        (nested, {"ns/controller": {"a.b": 1}, "/**": {"use_sim_time": True}}),
        ("-p mode:=pd", {"/**": {"mode": "pd"}}),
    ]


@pytest.fixture
def controller():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    node = ControllerNode(context=ctx)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_a_wrongly_typed_value_in_a_later_file_names_file_node_and_parameter(tmp_path, controller):
    bad = write(tmp_path / "late.yaml", section("controller", stale_timeout_s="fast"))
    argv = ["controller", "--ros-args", "--params-file", CONTROLLER_YAML, "--params-file", bad]
    with pytest.raises(ConfigError) as err:
        check_param_args(controller, argv)
    msg = str(err.value)
    assert msg.startswith(f"{bad}: controller stale_timeout_s: 'fast' is a string")
    assert "declares stale_timeout_s as a double" in msg and "\n" not in msg


@pytest.mark.parametrize(
    "doc, source, words",
    [
        (section("/**", reset_after_s=True), "file", "True is a bool"),
        (section("/**/controller", stale_timeout_s="fast"), "file", "'fast' is a string"),
        (section("/controller", max_range_m=12), "file", "(write 12.0)"),
        (section("controller", mode=["pid"]), "file", "is a string list"),
        (None, "-p min_range_m:=low", "'low' is a string"),
    ],
)
def test_wildcard_sections_and_p_values_are_checked_too(tmp_path, controller, doc, source, words):
    if doc is None:
        argv = ["controller", "--ros-args", "-p", source.split()[1]]
    else:
        source = write(tmp_path / "p.yaml", doc)
        argv = ["controller", "--ros-args", "--params-file", source]
    with pytest.raises(ConfigError, match=words.replace("(", r"\(").replace(")", r"\)")) as err:
        check_param_args(controller, argv)
    assert str(err.value).startswith(source)


def test_good_files_other_nodes_and_undeclared_keys_pass(tmp_path, controller):
    other = write(tmp_path / "o.yaml", {**section("motor", stale_timeout_s="fast"),
                                        **section("controller", not_a_param="x")})  # fmt: skip
    scenario = str(param_file("scenario.yaml"))
    argv = ["controller", "--ros-args", "--params-file", CONTROLLER_YAML, "--params-file",
            scenario, "--params-file", other, "-p", "stale_timeout_s:=0.3"]  # fmt: skip
    check_param_args(controller, argv)


def test_every_node_refuses_a_shadowed_wrongly_typed_value(tmp_path):
    """The issue's case on every node's console script: exit 2, one line, no traceback."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN_ID)}
    procs = {}
    ns = f"/pcheck{os.getpid()}"
    for node in NODES:
        fqn = f"{ns}/{node}"
        good = write(tmp_path / f"{node}_good.yaml", section(fqn, use_sim_time=False))
        bad = write(tmp_path / f"{node}_bad.yaml", section(fqn, use_sim_time="fast"))
        argv = [str(Path(sys.executable).parent / node), "--ros-args", "--params-file", good,
                "--params-file", bad, "-r", f"__ns:={ns}"]  # fmt: skip
        if node == "controller":
            argv[2:2] = ["--params-file", CONTROLLER_YAML]
        procs[node] = (bad, subprocess.Popen(argv, env=env, stdout=subprocess.PIPE,
                                             stderr=subprocess.PIPE, text=True))  # fmt: skip
    try:
        for node, (bad, p) in procs.items():
            out, err = p.communicate(timeout=60)
            assert p.returncode == 2, (node, out + err)
            ours = [ln for ln in err.splitlines() if ln.startswith("error:")]
            assert len(ours) == 1, (node, err)
            assert bad in ours[0] and f"{ns}/{node} use_sim_time" in ours[0], ours[0]
            assert "Traceback" not in err
    finally:
        for _, p in procs.values():
            if p.poll() is None:
                p.kill()
                p.communicate()


@pytest.mark.parametrize("how", ["-p", "file"])
def test_every_node_refuses_a_wrongly_typed_use_sim_time_in_one_line(tmp_path, how):
    """use_sim_time is declared by rclpy's TimeSource inside Node.__init__, so a winning
    value of the wrong type raised there, past every check of ours: a traceback and exit
    1. Now exit 2 and one line naming the source, the parameter and the types."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN_ID)}
    bad = write(tmp_path / "bad.yaml", section("/**", use_sim_time=3))
    args = ["-p", "use_sim_time:=fast"] if how == "-p" else ["--params-file", bad]
    source = "-p use_sim_time:=fast" if how == "-p" else bad
    ns = f"/usim{os.getpid()}"
    procs = {}
    for node in NODES:
        argv = [str(Path(sys.executable).parent / node), "--ros-args", *args,
                "-r", f"__ns:={ns}"]  # fmt: skip
        procs[node] = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE,
                                       stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        for node, p in procs.items():
            out, err = p.communicate(timeout=60)
            assert p.returncode == 2, (node, out + err)
            ours = [ln for ln in err.splitlines() if ln.startswith("error:")]
            assert len(ours) == 1, (node, err)
            assert ours[0].startswith(f"error: {source}: use_sim_time: "), ours[0]
            assert "expecting type 'BOOL'" in ours[0] and "Traceback" not in err
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.communicate()


@pytest.mark.parametrize(
    "layers, named",
    [  # (another node's valid value, and a correct -p after the wrong one)
        ([("-p", "use_sim_time:=fast"), ("file", section("sim", use_sim_time=True))], 0),
        ([("-p", "use_sim_time:=false"), ("file", section("controller", use_sim_time="fast")),
          ("-p", "use_sim_time:=true")], 1),
    ],
)  # fmt: skip
def test_a_refused_use_sim_time_names_the_source_of_the_refused_value(tmp_path, layers, named):
    """Several sources set use_sim_time; the line names the one whose value was refused,
    not merely the last one that sets it."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN_ID)}
    argv, sources = [str(Path(sys.executable).parent / "controller"), "--ros-args"], []
    for k, (kind, what) in enumerate(layers):
        if kind == "-p":
            argv += ["-p", what]
            sources.append(f"-p {what}")
        else:
            f = write(tmp_path / f"l{k}.yaml", what)
            argv += ["--params-file", f]
            sources.append(f)
    p = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stdout + p.stderr
    line = next(ln for ln in p.stderr.splitlines() if ln.startswith("error:"))
    assert line.startswith(f"error: {sources[named]}: use_sim_time: "), line


# ---------------------------------------------------------------------------------------------
# Controller net files: validated whenever set
# ---------------------------------------------------------------------------------------------


def test_a_bad_pd_file_is_refused_at_start_even_in_pid_mode(tmp_path):
    bad = tmp_path / "garbage.json"
    bad.write_text("{not json")
    h = Harness()
    try:
        with pytest.raises(ControllerFileError, match=r"garbage\.json"):
            h.add(ControllerNode, mode="pid", pd_file=str(bad))
        with pytest.raises(ControllerFileError, match=r"is a 'pd' net, but this slot needs"):
            h.add(ControllerNode, mode="pd", i_file=str(write_net(tmp_path, "pd", "lif")))
    finally:
        h.close()


def test_a_bad_net_file_set_at_run_time_is_refused_whatever_the_mode(tmp_path):
    h = Harness()
    try:
        node = h.add(ControllerNode, mode="pid")
        res = node.set_parameters([Parameter("i_file", value=str(tmp_path / "absent.json"))])[0]
        assert not res.successful and "absent.json" in res.reason and node.i_file == ""
        good = str(write_net(tmp_path, "i", "iwta"))
        assert node.set_parameters([Parameter("i_file", value=good)])[0].successful
        assert node.i_file == good and node.mode == "pid"
    finally:
        h.close()


# ---------------------------------------------------------------------------------------------
# Servo reversal time: one definition
# ---------------------------------------------------------------------------------------------


def test_servo_reversal_time_is_defined_once_in_blimp_yaml():
    motor = yaml.safe_load(param_file("motor.yaml").read_text())["motor"]["ros__parameters"]
    assert "servo_reversal_time_s" not in motor
    h = Harness()
    try:
        node = h.add(MotorNode)
        blimp = default_blimp_params().actuator.servo_reversal_time_s
        assert node.servo_reversal_time_s == blimp == node.seq.servo_reversal_time_s
        slow = h.add(MotorNode, servo_reversal_time_s=0.8)  # -p servo_reversal_time_s:=0.8
        assert slow.seq.servo_reversal_time_s == 0.8
    finally:
        h.close()


def test_motor_default_follows_blimp_yaml(monkeypatch):
    import dataclasses

    from blimp_snn_ros.nodes import motor

    base = default_blimp_params()
    changed = dataclasses.replace(
        base, actuator=dataclasses.replace(base.actuator, servo_reversal_time_s=0.7)
    )
    monkeypatch.setattr(motor, "default_blimp_params", lambda: changed)
    h = Harness()
    try:
        assert h.add(MotorNode).seq.servo_reversal_time_s == 0.7
    finally:
        h.close()


@pytest.mark.parametrize("value", ["1e-1", "5E-1", "2.5e0"])
def test_a_double_in_exponent_form_is_accepted(tmp_path, controller, value):
    """rcl types 1e-1 as a double (PyYAML, whose floats need a dot, read it as a string,
    and the check refused a valid value as 'a string')."""
    f = write(tmp_path / "e.yaml", {})
    f_text = f"controller:\n  ros__parameters:\n    stale_timeout_s: {value}\n"
    Path(f).write_text(f_text)
    check_param_args(controller, ["controller", "--ros-args", "-p", f"stale_timeout_s:={value}",
                                  "--params-file", f])  # fmt: skip


def test_a_utf16_params_file_is_checked_not_crashed_on(tmp_path, controller):
    """libyaml (rcl) reads UTF-16 with a byte order mark; the check read it as UTF-8 and
    raised UnicodeDecodeError (a traceback at every node's start)."""
    bad = tmp_path / "u16.yaml"
    bad.write_bytes("controller:\n  ros__parameters:\n    stale_timeout_s: fast\n".encode("utf-16"))
    with pytest.raises(ConfigError, match="'fast' is a string"):
        check_param_args(controller, ["controller", "--ros-args", "--params-file", str(bad)])
    good = tmp_path / "g16.yaml"
    good.write_bytes("controller:\n  ros__parameters:\n    mode: pd\n".encode("utf-16"))
    check_param_args(controller, ["controller", "--ros-args", "--params-file", str(good)])


@pytest.mark.parametrize("value", ["233", "999", "9" * 5000, "0x1F4", "0400", "-1"])
def test_a_domain_id_beyond_fast_dds_ports_is_refused_in_one_line(value):
    """Fast DDS printed its own coloured error and ended the node with exit 1, naming no
    variable; now exit 2 and one line naming ROS_DOMAIN_ID."""
    env = {**os.environ, "ROS_DOMAIN_ID": value}
    p = subprocess.run([str(Path(sys.executable).parent / "motor")], env=env,
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: ROS_DOMAIN_ID {value[:40]}")
    assert "need 0-232 (Fast DDS's port range" in lines[0]


@pytest.mark.parametrize("value", ["0100", "0000", "77"])
def test_a_domain_id_rcl_reads_in_range_is_not_refused(value):
    """0100 is octal 64 to rcl (strtoul base 0): a valid domain."""
    from blimp_snn_ros.domain import domain_id_problem

    assert domain_id_problem(value) is None


def test_a_parameter_the_node_does_not_declare_is_reported_not_refused(tmp_path, controller):
    """A typo (-p stale_timeout, or in the node's own section) is ignored by rclpy without
    a word: it is returned (and logged as a warning); a wildcard section's other keys,
    shared with other nodes, are not reported."""
    f = write(tmp_path / "t.yaml", {**section("controller", max_rang_m=5.0),
                                    **section("/**", path="runs/x.mcap")})  # fmt: skip
    argv = ["controller", "--ros-args", "-p", "stale_timeout:=1.0", "--params-file", f,
            "-p", "stale_timeout_s:=0.3"]  # fmt: skip
    assert check_param_args(controller, argv) == [
        ("-p stale_timeout:=1.0", "stale_timeout"), (f, "max_rang_m"),
    ]
    shipped = ["controller", "--ros-args", "--params-file", CONTROLLER_YAML, "--params-file",
               str(param_file("scenario.yaml"))]  # fmt: skip
    assert check_param_args(controller, shipped) == []


def test_a_p_value_with_a_node_prefix_is_checked_for_that_node_only(controller):
    """rcl's -p node:param:=value: checked (and reported if undeclared) for that node, and
    no warning on other nodes (it was read as a parameter named 'other:foo')."""
    base = ["controller", "--ros-args"]
    with pytest.raises(ConfigError, match="'fast' is a string"):
        check_param_args(controller, [*base, "-p", "controller:stale_timeout_s:=fast"])
    assert check_param_args(controller, [*base, "-p", "other:stale_timeout_s:=fast",
                                         "-p", "other:foo:=1"]) == []  # fmt: skip
    assert check_param_args(controller, [*base, "-p", "controller:foo:=1"]) == [
        ("-p controller:foo:=1", "foo")
    ]


@pytest.mark.parametrize(
    "argv, stray, hint",
    [
        (["controller", "-p", "mode:=pd"], "-p mode:=pd", "controller --ros-args -p mode:=pd"),
        (["controller", "mode:=pd"], "mode:=pd", "-p mode:=pd (a parameter) or -r mode:=pd"),
        (["sim", "-r", "range:=/x"], "-r range:=/x", "sim --ros-args -r range:=/x"),
        (["motor", "--ros-args", "-p", "a:=1", "--", "extra"], "extra", None),
        (["/opt/bin/lidar", "--port", "/dev/ttyS0", "--ros-args"], "--port /dev/ttyS0", None),
    ],
)  # fmt: skip
def test_an_argument_outside_ros_args_is_named_with_how_to_write_it(argv, stray, hint):
    text = stray_args(argv)
    name = os.path.basename(argv[0])
    assert text.startswith(f"{name} takes no arguments outside --ros-args; got: {stray}"), text
    assert (hint in text) if hint else "e.g." not in text, text


@pytest.mark.parametrize(
    "argv",
    [["controller"], ["controller", "--ros-args", "-p", "mode:=pd"],
     ["c", "--ros-args", "-p", "a:=1", "--", "--ros-args", "-r", "__ns:=/x"],
     ["c", "--ros-args", "--params-file", "f.yaml", "-p", "controller:mode:=pd", "--"]],
)  # fmt: skip
def test_arguments_inside_ros_args_are_not_stray(argv):
    assert stray_args(argv) == ""


def test_every_node_refuses_a_parameter_given_without_ros_args():
    """``controller -p mode:=pd`` (``--ros-args`` forgotten) used to fly ``pid``, the
    default, with only rcl's warning about remap syntax: now every node's script exits 2
    with one line that names the arguments and the right way to write them."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN_ID)}
    procs = {node: subprocess.Popen(
        [str(Path(sys.executable).parent / node), "-p", "use_sim_time:=true"], env=env,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for node in NODES}
    try:
        for node, p in procs.items():
            out, err = p.communicate(timeout=60)
            assert p.returncode == 2, (node, out + err)
            ours = [ln for ln in err.splitlines() if ln.startswith("error:")]
            assert ours == [f"error: {node} takes no arguments outside --ros-args; got: -p "
                            f"use_sim_time:=true. ROS arguments go after --ros-args, e.g. "
                            f"{node} --ros-args -p use_sim_time:=true"], (node, err)
            assert "Traceback" not in err and "[rcl]" not in err, err
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.communicate()


@pytest.mark.parametrize("bad_doc", [1, 2])
def test_every_document_of_a_params_file_is_checked(tmp_path, controller, bad_doc):
    """rcl reads every document of a params file (``---`` between them), a later one's
    value over an earlier one's. The check read one document: a multi-document file raised
    in its parser, was skipped, and ``stale_timeout_s: fast`` shadowed by a later document
    flew with 0.5 without a word (seen: the node ran)."""
    docs = [section("controller", stale_timeout_s=0.5, mode="pd") for _ in range(2)]
    docs[bad_doc - 1] = section("controller", stale_timeout_s="fast")
    f = tmp_path / "multi.yaml"
    f.write_text(yaml.safe_dump_all(docs))
    with pytest.raises(ConfigError) as err:
        check_param_args(controller, ["controller", "--ros-args", "--params-file", str(f)])
    assert str(err.value).startswith(f"{f} (document {bad_doc}): controller stale_timeout_s: "
                                     "'fast' is a string"), err.value  # fmt: skip
    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump_all([section("controller", mode="pd"),
                                        section("controller", stale_timeout_s=0.3)]))
    assert [s for s, _ in param_sources(["c", "--ros-args", "--params-file", str(good)])] == [
        f"{good} (document 1)", f"{good} (document 2)"]
    check_param_args(controller, ["controller", "--ros-args", "--params-file", str(good)])


def test_a_section_for_this_node_that_rcl_will_not_apply_is_named(tmp_path):
    """Under a namespace ``params/motor.yaml``'s ``motor:`` section stops applying (rcl
    matches full names): the motor drove the default GPIO line, without a word. The
    section is now named in a warning (also beside a ``/**`` section that does apply);
    a matching section, other nodes' sections and -p values are not."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    node = ControllerNode(context=ctx, namespace="/blimp")
    try:
        plain = write(tmp_path / "plain.yaml", section("controller", mode="pd"))
        other = write(tmp_path / "other.yaml", section("motor", backend="sim"))
        both = write(tmp_path / "both.yaml", {**section("controller", mode="pd"),
                                              **section("/**", use_sim_time=False)})  # fmt: skip
        right = write(tmp_path / "right.yaml", section("/**/controller", mode="pd"))
        argv = ["controller", "--ros-args", "--params-file", plain, "--params-file", other,
                "--params-file", both, "--params-file", right, "-p", "mode:=pd"]  # fmt: skip
        assert missed_sections(node, argv) == [(plain, "controller"), (both, "controller")]
        check_param_args(node, argv)  # (a warning, not a refusal: ROS's rule is kept)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_a_double_star_section_matches_a_node_without_a_namespace(tmp_path, controller):
    """``/**/controller`` is ``/controller`` too (``**``: any number of names, none
    included), as rcl applies it: it was taken as needing a namespace, so a wrongly typed
    value there went unchecked, and a warning told the user to name the section what it was
    already named."""
    good = write(tmp_path / "good.yaml", section("/**/controller", mode="pd"))
    argv = ["controller", "--ros-args", "--params-file", good]
    assert missed_sections(controller, argv) == []
    check_param_args(controller, argv)
