"""Bad input never takes a node down: refused with a reason, zero thrust, WARN, exit 2 at start.

One test per input the review found crashing or silently accepted: a run-time file a loader
chokes on, schedule holds and heights out of bounds, empty list parameters, an absurd
actuator effort, non-finite motor commands, a stop while thrust is commanded, and a signal
during a node's imports.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from ros_harness import DOMAIN_ID, Harness  # noqa: E402
from sensor_msgs.msg import JointState, Range  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from blimp_snn_core.errors import ConfigError  # noqa: E402
from blimp_snn_core.gate import MAX_RANGE_M, MIN_RANGE_M  # noqa: E402
from blimp_snn_ros import common, startup  # noqa: E402
from blimp_snn_ros.common import COMMAND_QOS, OK, SENSOR_QOS, SETPOINT_QOS, WARN  # noqa: E402
from blimp_snn_ros.nodes import controller as controller_mod  # noqa: E402
from blimp_snn_ros.nodes import setpoint as setpoint_mod  # noqa: E402
from blimp_snn_ros.nodes import sim as sim_mod  # noqa: E402
from blimp_snn_ros.nodes.controller import ControllerNode  # noqa: E402
from blimp_snn_ros.nodes.setpoint import MAX_HOLD_S, SetpointNode, load_schedule_file  # noqa: E402

NOT_UTF8 = b"\xff\xfe\x00\x01binary"


def exe(name: str) -> str:
    return str(Path(sys.executable).parent / name)


def env() -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(DOMAIN_ID), "NUMBA_NUM_THREADS": "1"}


def start_fails(name: str, *ros_args: str) -> str:
    """Run node ``name`` with ``ros_args``; assert exit 2 with one ``error:`` line; return it."""
    r = subprocess.run([exe(name), "--ros-args", *ros_args], env=env(), capture_output=True,
                       text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    ours = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(ours) == 1, r.stderr
    return ours[0]


def undecodable(*_args, **_kwargs):
    """A loader surprised by a file's bytes (what a YAML loader without a UTF-8 check raised)."""
    raise UnicodeDecodeError("utf-8", NOT_UTF8, 0, 1, "invalid start byte")


# -- 1. a bad file set at run time, or at start ---------------------------------------------


@pytest.fixture
def flying():
    """A controller Rig (test_controller_node) commanding up thrust."""
    from test_controller_node import Rig

    rig = Rig()
    rig.setpoint(1.0)
    assert rig.tick(0.5) > 0
    yield rig
    rig.close()


def test_controller_refuses_a_non_utf8_gains_file_at_run_time_and_flies_on(flying, tmp_path):
    bad = tmp_path / "bin.yaml"
    bad.write_bytes(NOT_UTF8)
    before = flying.node.controller
    res = flying.node.set_parameters([Parameter("gains_file", value=str(bad))])[0]
    assert not res.successful and "bin.yaml" in res.reason
    assert flying.node.controller is before and flying.node.gains_file == ""
    assert flying.tick(0.5) > 0


def test_controller_names_parameter_and_file_when_its_loader_is_surprised(
    flying, tmp_path, monkeypatch
):
    """The node's own last resort, whatever the core loader does with the bytes."""
    bad = tmp_path / "bin.yaml"
    bad.write_bytes(NOT_UTF8)
    monkeypatch.setattr(controller_mod, "load_pid_gains", undecodable)
    res = flying.node.set_parameters([Parameter("gains_file", value=str(bad))])[0]
    assert not res.successful
    assert "gains_file" in res.reason and str(bad) in res.reason
    assert "UnicodeDecodeError" in res.reason
    assert flying.tick(0.5) > 0


def test_controller_refuses_any_exception_of_a_build_through_the_service(flying, monkeypatch):
    """A bug while building (not a file error) still refuses: the caller gets an answer."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    def broken(*_args, **_kwargs):
        raise RuntimeError("a bug in the build")

    monkeypatch.setattr(controller_mod, "build_controller", broken)
    client = flying.h.probe.create_client(
        SetParameters, f"{flying.h.namespace}/controller/set_parameters"
    )
    flying.h.spin_until(client.service_is_ready, "the controller's parameter service")
    value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="pd")
    future = client.call_async(
        SetParameters.Request(parameters=[ParameterMsg(name="mode", value=value)])
    )
    flying.h.spin_until(future.done, "the answer to set_parameters")
    result = future.result().results[0]
    assert not result.successful
    assert "mode='pd'" in result.reason and "RuntimeError" in result.reason
    assert flying.node.mode == "pid"
    assert flying.tick(0.5) > 0


def test_guarded_callbacks_refuse_or_log_what_they_raise():
    """common.add_parameter_callbacks: the last resort of every node's parameter callbacks."""
    h = Harness()
    try:
        node = rclpy.create_node("guarded", namespace=h.namespace, context=h.context)
        node.declare_parameter("x", 1.0)
        node.declare_parameter("y", 1.0)
        applied: list[str] = []

        def validate(params):
            if any(p.name == "x" for p in params):
                raise ZeroDivisionError("validate")
            return common.accept()

        def apply(params):
            applied.append(params[0].name)
            raise KeyError("apply")

        common.add_parameter_callbacks(node, validate, apply)
        res = node.set_parameters([Parameter("x", value=2.0)])[0]
        assert not res.successful and "x=2.0" in res.reason and "ZeroDivisionError" in res.reason
        assert node.get_parameter("x").value == 1.0
        res = node.set_parameters([Parameter("y", value=3.0)])[0]
        assert res.successful and applied == ["y"]  # the apply error was logged, not raised
        node.destroy_node()
    finally:
        h.close()


def test_controller_start_with_a_surprising_file_is_a_config_error_naming_it(
    tmp_path, monkeypatch
):
    bad = tmp_path / "bin.yaml"
    bad.write_bytes(NOT_UTF8)
    monkeypatch.setattr(controller_mod, "load_pid_gains", undecodable)
    h = Harness()
    try:
        with pytest.raises(ConfigError, match=r"bin\.yaml: gains_file: cannot be loaded"):
            h.add(ControllerNode, gains_file=str(bad))
    finally:
        h.close()


def test_a_bug_while_loading_keeps_its_type_at_start(tmp_path, monkeypatch):
    """Only file-content errors become exit-2 input errors; a NameError stays a bug."""

    def buggy(*_args, **_kwargs):
        raise NameError("name 'x' is not defined")

    monkeypatch.setattr(controller_mod, "load_pid_gains", buggy)
    h = Harness()
    try:
        with pytest.raises(NameError):
            h.add(ControllerNode, gains_file=str(tmp_path / "g.yaml"))
    finally:
        h.close()


@pytest.mark.parametrize(
    "node, param",
    [("controller", "gains_file"), ("sim", "params_file"), ("setpoint", "file")],
)
def test_a_non_utf8_file_at_start_exits_2_with_one_line(node, param, tmp_path):
    bad = tmp_path / "bin.yaml"
    bad.write_bytes(NOT_UTF8)
    extra = ["-p", "schedule:=file"] if node == "setpoint" else []
    line = start_fails(node, *extra, "-p", f"{param}:={bad}")
    assert str(bad) in line


def test_setpoint_refuses_an_infinite_hold_at_run_time_and_keeps_its_schedule(tmp_path):
    ok = tmp_path / "ok.yaml"
    ok.write_text("steps:\n  - {altitude_m: 1.0, hold_s: 5}\n")
    inf = tmp_path / "inf.yaml"
    inf.write_text("steps:\n  - {altitude_m: 1.0, hold_s: .inf}\n")
    h = Harness()
    try:
        node = h.add(SetpointNode, schedule="file", file=str(ok))
        before = node.schedule
        res = node.set_parameters([Parameter("file", value=str(inf))])[0]
        assert not res.successful and "inf.yaml" in res.reason and "hold_s" in res.reason
        assert node.schedule is before and node.values["file"] == str(ok)
    finally:
        h.close()


def test_setpoint_names_the_file_when_its_loader_is_surprised(tmp_path, monkeypatch):
    ok = tmp_path / "ok.yaml"
    ok.write_text("steps:\n  - {altitude_m: 1.0, hold_s: 5}\n")
    h = Harness()
    try:
        node = h.add(SetpointNode, schedule="file", file=str(ok))
        monkeypatch.setattr(setpoint_mod, "load_schedule_file", undecodable)
        res = node.set_parameters([Parameter("file", value="/tmp/other.yaml")])[0]
        assert not res.successful
        assert "/tmp/other.yaml: file: cannot be loaded (UnicodeDecodeError" in res.reason
        assert node.values["file"] == str(ok)
    finally:
        h.close()


def test_sim_refuses_a_buoyancy_change_its_loader_chokes_on(monkeypatch):
    from test_sim_node import Rig

    rig = Rig()
    try:
        trim = rig.node.blimp.net_buoyancy_n
        monkeypatch.setattr(sim_mod, "load_blimp_params", undecodable)
        res = rig.node.set_parameters([Parameter("buoyancy", value="neutral")])[0]
        assert not res.successful and "buoyancy='neutral'" in res.reason
        assert rig.node.buoyancy == "" and rig.node.blimp.net_buoyancy_n == trim  # (the default)
        res = rig.node.set_parameters([Parameter("disturbance_n", value=0.01)])[0]
        assert res.successful  # apply reads no file: the preset from the start stands
        assert rig.node.blimp.net_buoyancy_n == trim and rig.node.blimp.disturbance_n == 0.01
    finally:
        rig.close()


# -- 2. schedule holds and heights ------------------------------------------------------------


@pytest.mark.parametrize(
    "step, where",
    [
        ("{altitude_m: 1.0, hold_s: .inf}", r"steps\[0\]\.hold_s: must be a number in"),
        ("{altitude_m: 1.0, hold_s: 1.0e+13}", r"steps\[0\]\.hold_s: must be a number in"),
        ("{altitude_m: 1.0, hold_s: 1.0e+300}", r"steps\[0\]\.hold_s: must be a number in"),
        ("{altitude_m: 1.0, hold_s: .nan}", r"steps\[0\]\.hold_s: must be a number in"),
        ("{altitude_m: 50.0, hold_s: 5}", r"steps\[0\]\.altitude_m: must be a number in"),
        ("{altitude_m: -0.0, hold_s: 5}", r"steps\[0\]\.altitude_m: must be a number in"),
        ("{altitude_m: .nan, hold_s: 5}", r"steps\[0\]\.altitude_m: must be a number in"),
    ],
)
def test_schedule_file_holds_and_heights_are_bounded(tmp_path, step, where):
    f = tmp_path / "s.yaml"
    f.write_text(f"steps:\n  - {step}\n")
    with pytest.raises(ConfigError, match=rf"s\.yaml: {where}"):
        load_schedule_file(f)


def test_schedule_file_bounds_are_the_parameter_bound_and_the_controller_range(tmp_path):
    f = tmp_path / "edge.yaml"
    f.write_text(f"steps:\n  - {{altitude_m: {MIN_RANGE_M}, hold_s: 1}}\n"
                 f"  - {{altitude_m: {MAX_RANGE_M}, hold_s: 1}}\n")  # fmt: skip
    assert list(load_schedule_file(f).levels) == [MIN_RANGE_M, MAX_RANGE_M]
    f.write_text("steps:\n" + f"  - {{altitude_m: 1.0, hold_s: {MAX_HOLD_S}}}\n" * 2)
    with pytest.raises(ConfigError, match=r"steps: the schedule would last 2e\+06 s"):
        load_schedule_file(f)


def test_schedule_file_not_utf8_names_the_file(tmp_path):
    f = tmp_path / "bin.yaml"
    f.write_bytes(NOT_UTF8)
    with pytest.raises(ConfigError, match=r"bin\.yaml: not UTF-8 text"):
        load_schedule_file(f)


def test_levels_the_controller_refuses_are_refused_at_start_and_at_run_time():
    h = Harness()
    try:
        with pytest.raises(ConfigError, match=r"levels\[0\]: must be a number in \[0\.1, 12"):
            h.add(SetpointNode, levels=[-5.0, 100.0])
    finally:
        h.close()
    h = Harness()
    try:
        node = h.add(SetpointNode, levels=[0.5, 1.0])
        res = node.set_parameters([Parameter("levels", value=[1.0, 100.0])])[0]
        assert not res.successful and "levels[1]" in res.reason and "100.0" in res.reason
        assert list(node.schedule.levels) == [0.5, 1.0]
    finally:
        h.close()


# -- 3. empty list parameters -------------------------------------------------------------------


@pytest.mark.parametrize(
    "node, param",
    [("setpoint", "levels"), ("recorder", "topics"), ("motor", "motor_channels")],
)
def test_an_empty_list_parameter_exits_2_naming_it(node, param, tmp_path):
    path = ["-p", f"path:={tmp_path / 'r.mcap'}"] if node == "recorder" else []
    line = start_fails(node, *path, "-p", f"{param}:=[]")
    assert f"{param}: an empty list is not allowed" in line
    f = tmp_path / "p.yaml"
    f.write_text(f"{node}:\n  ros__parameters:\n    {param}: []\n")
    line = start_fails(node, *path, "--params-file", str(f))
    assert f"{param}: an empty list is not allowed" in line
    assert not (tmp_path / "r.mcap").exists()


# -- 4. actuator efforts the motor never sends -------------------------------------------------


@pytest.mark.parametrize("rig", [{"real_time_factor": 5.0, "actuator_timeout_s": 10.0}],
                         indirect=True)  # fmt: skip
@pytest.mark.parametrize(
    "effort, servo, reason",
    [(-1.0, 0.0, "effort -1 V outside"), (1.0, 10.0, "position 10 rad outside"),
     (math.inf, 0.0, "not finite")],
)  # fmt: skip
def test_sim_ignores_and_reports_an_actuator_effort_outside_the_contract(
    rig, effort, servo, reason
):
    diags: list = []
    rig.probe.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda m: diags.extend(s for s in m.status if s.name.rpartition("/")[2] == "sim"), 10,
    )  # fmt: skip
    rig.act.publish(JointState(name=["servo", "motor"], position=[0.0, 0.0], effort=[0.0, 1.0]))
    rig.act.publish(JointState(name=["servo", "motor"], position=[servo, 0.0],
                               effort=[0.0, effort]))  # fmt: skip
    end = time.monotonic() + 20.0
    while not any(d.level == WARN and reason in d.message for d in diags):
        assert time.monotonic() < end, [(d.level, d.message) for d in diags]
        rig.spin(0.05)
    assert rig.node.bad_actuator_msgs == 1
    assert rig.node.motor_v == 1.0 and rig.node.servo_deg == 0.0  # the last good state
    assert math.isfinite(rig.alt[-1])
    rig.act.publish(JointState(name=["servo", "motor"], position=[0.0, 0.0], effort=[0.0, 3.3]))
    rig.spin(0.3)
    assert rig.node.motor_v == 3.3  # the contract's top (u_max) is taken


@pytest.mark.parametrize("rig", [{"real_time_factor": 5.0, "actuator_timeout_s": 10.0}],
                         indirect=True)  # fmt: skip
@pytest.mark.parametrize("effort", [4.0, 1e300])
def test_sim_saturates_and_reports_an_effort_above_u_max(rig, effort):
    diags: list = []
    rig.probe.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda m: diags.extend(s for s in m.status if s.name.rpartition("/")[2] == "sim"), 10,
    )  # fmt: skip
    rig.act.publish(JointState(name=["servo", "motor"], position=[0.0, 0.0],
                               effort=[0.0, effort]))  # fmt: skip
    end = time.monotonic() + 20.0
    while not any(d.level == WARN and "above u_max 3.3 V saturated" in d.message for d in diags):
        assert time.monotonic() < end, [(d.level, d.message) for d in diags]
        rig.spin(0.05)
    assert rig.node.saturated_actuator_msgs == 1 and rig.node.bad_actuator_msgs == 0
    assert rig.node.motor_v == 3.3  # the blimp's u_max, not the message's value
    assert math.isfinite(rig.alt[-1])


@pytest.fixture
def rig(request):
    from test_sim_node import Rig

    r = Rig(**getattr(request, "param", {}))
    yield r
    r.close()


# -- 5. the controller's last command is 0 V ---------------------------------------------------


def test_controller_close_publishes_zero_volts(flying):
    assert flying.got["motor_command"][-1] > 0
    n = len(flying.got["motor_command"])
    flying.node.close()
    flying.h.spin_until(lambda: len(flying.got["motor_command"]) > n, "the 0 V command")
    assert flying.got["motor_command"][-1] == 0.0
    flying.h.set_time(round(flying.h.t + 0.3, 6))  # no tick after close
    assert flying.got["motor_command"][-1] == 0.0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_controller_stopped_while_thrusting_sends_zero_volts_last(sig):
    """The console script on wall time, fed a range below the setpoint until it has exited."""
    from rclpy.executors import SingleThreadedExecutor

    ns = f"/ctrl_stop_{os.getpid()}_{time.monotonic_ns() % 10**6}"
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    probe = rclpy.create_node("probe", namespace=ns, context=ctx)
    range_pub = probe.create_publisher(Range, "range", SENSOR_QOS)
    sp_pub = probe.create_publisher(Float64, "altitude_setpoint", SETPOINT_QOS)
    cmds: list[float] = []
    probe.create_subscription(Float64, "motor_command", lambda m: cmds.append(m.data),
                              COMMAND_QOS)  # fmt: skip
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(probe)
    proc = subprocess.Popen([exe("controller"), "--ros-args", "-r", f"__ns:={ns}"], env=env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip

    def feed(seconds: float, until=lambda: False) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            range_pub.publish(Range(range=0.5))
            for _ in range(2):
                ex.spin_once(timeout_sec=0.01)
            if until():
                return True
        return False

    try:
        sp_pub.publish(Float64(data=1.0))
        assert feed(60.0, lambda: sum(u > 0 for u in cmds) >= 3), cmds[-5:]
        proc.send_signal(sig)
        while proc.poll() is None:  # the range keeps coming: a tick would fly on
            assert feed(0.05) is False
            assert len(cmds) < 10_000
        feed(0.5)
        out = proc.communicate(timeout=15)[0].decode(errors="replace")
        assert proc.returncode == 0, out
        assert "Traceback" not in out
        assert cmds[-1] == 0.0, cmds[-5:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        ex.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown(context=ctx)


# -- 6. the motor reports non-finite commands ------------------------------------------------


def test_motor_warns_naming_non_finite_commands_since_the_last_report():
    from test_motor_node import Rig

    rig = Rig()
    diags: list = []
    rig.h.probe.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda m: diags.extend(s for s in m.status if s.name.rpartition("/")[2] == "motor"), 10,
    )  # fmt: skip
    try:
        rig.hold(1.0, 1.2)
        assert diags and diags[-1].level == OK, [(d.level, d.message) for d in diags]
        n = len(diags)
        for u in (math.nan, math.inf, -math.inf, math.nan):
            rig.command(u)
            assert rig.motor_v == 0.0
        rig.hold(1.0, 1.2)
        warned = [d for d in diags[n:] if d.level == WARN]
        assert warned, [(d.level, d.message) for d in diags[n:]]
        assert "4 non-finite commands since the last report (nan, inf, -inf, ...)" in (
            warned[0].message
        )
        rig.hold(1.0, 1.2)
        assert diags[-1].level == OK, diags[-1].message  # none since: OK again
    finally:
        rig.h.close()


# -- 7. a signal during a node's imports ---------------------------------------------------------

SLOW_START = """\
import sys, time
import blimp_snn_ros  # the console script's first import of ours
print("armed", flush=True)
time.sleep(30)  # stands for rclpy, numpy and the messages loading
from blimp_snn_ros.nodes.{node} import main
sys.exit(main())
"""


def installed(tmp_path: Path, name: str) -> Path:
    """Where console script ``name`` would be: a folder with ``blimp-snn`` and
    ``controller`` beside it, as every install puts our scripts (startup.script_name)."""
    folder = tmp_path / "bin"
    folder.mkdir(exist_ok=True)
    for sibling in ("blimp-snn", "controller"):
        (folder / sibling).touch()
    return folder / name


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_while_a_node_script_imports_exits_0_quietly(sig, tmp_path):
    script = installed(tmp_path, "setpoint")  # a console script of ours: the handler arms
    script.write_text(SLOW_START.format(node="setpoint"))
    p = subprocess.Popen([sys.executable, str(script)], env=env(), stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)  # fmt: skip
    try:
        assert p.stdout.readline().strip() == "armed"
        p.send_signal(sig)
        out = p.communicate(timeout=10)[0]
        assert p.returncode == 0, out
        assert "Traceback" not in out and "KeyboardInterrupt" not in out
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_conducted_node_signalled_during_python_start_up_exits_0_quietly(sig):
    # Before any code of ours runs (Python's site, the editable finder: the first ~60 ms) a
    # SIGINT gave a KeyboardInterrupt traceback and exit 1 or -2; start_node holds it.
    from blimp_snn_ros.graph.conductor import start_node

    exe = str(Path(sys.executable).parent / "setpoint")
    for delay_s in (0.0, 0.005, 0.01, 0.02, 0.03, 0.05):
        p = start_node([exe, "--ros-args", "-p", "levels:=[0.5]"], env=env(),
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
        try:
            time.sleep(delay_s)
            p.send_signal(sig)
            out = p.communicate(timeout=30)[0]
            assert p.returncode == 0, (delay_s, p.returncode, out)
            assert "Traceback" not in out and "KeyboardInterrupt" not in out, (delay_s, out)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()


def test_start_node_leaves_this_process_signal_mask_as_it_was():
    from blimp_snn_ros.graph.conductor import start_node

    before = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    p = start_node([sys.executable, "-c", "pass"])
    p.wait(timeout=30)
    assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == before


def test_the_start_up_handler_unblocks_the_signals_a_conductor_held(monkeypatch, tmp_path):
    main = sys.modules["__main__"]
    monkeypatch.setattr(main, "__file__", str(installed(tmp_path, "motor")), raising=False)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        assert startup.arm()
        held = signal.pthread_sigmask(signal.SIG_BLOCK, [])
        assert signal.SIGINT not in held and signal.SIGTERM not in held
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for s, h in handlers.items():
            signal.signal(s, h)
        startup._ORIGINAL.clear()


CLI_SLOW_START = """\
import sys, time
import blimp_snn_ros  # the console script's first import of ours
print("armed", flush=True)
if sys.argv[1:] == ["wait"]:
    time.sleep(30)  # stands for torch, numba and the rest of the command table loading
from blimp_snn_ros.cli import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_while_the_cli_imports_exits_128_plus_the_signal_in_one_line(sig, tmp_path):
    script = installed(tmp_path, "blimp-snn")  # the command line's script: its handler arms
    script.write_text(CLI_SLOW_START)
    p = subprocess.Popen([sys.executable, str(script), "wait"], env=env(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert p.stdout.readline().strip() == "armed"
        p.send_signal(sig)
        out, err = p.communicate(timeout=10)
        assert p.returncode == 128 + sig, (p.returncode, out, err)
        assert err.strip() == f"blimp-snn: {signal.Signals(sig).name} while starting; nothing done"
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_the_cli_gives_its_commands_python_s_own_sigint_back(monkeypatch, capsys, tmp_path):
    # Once imported, main() disarms: a command (train saves its controller on Ctrl-C) gets
    # KeyboardInterrupt again, not the start-up exit.
    from blimp_snn_ros import cli

    script = str(installed(tmp_path, "blimp-snn"))
    monkeypatch.setattr(sys.modules["__main__"], "__file__", script, raising=False)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert startup.arm()
        assert signal.getsignal(signal.SIGINT) is not before[signal.SIGINT]
        assert cli.main(["--help"]) == 0
        for s, h in before.items():
            assert signal.getsignal(s) is h
    finally:
        for s, h in before.items():
            signal.signal(s, h)
        startup._ORIGINAL.clear()


@pytest.mark.parametrize("where", ["alone", "installed"])
def test_a_users_own_script_called_sim_keeps_its_handlers_unless_installed_as_ours(where,
                                                                                   tmp_path):
    script = tmp_path / "sim" if where == "alone" else installed(tmp_path, "sim")
    script.write_text(textwrap.dedent("""\
        import signal
        before = signal.getsignal(signal.SIGINT)
        import blimp_snn_ros.graph.conductor
        print(signal.getsignal(signal.SIGINT) is before)
    """))
    r = subprocess.run([sys.executable, str(script)], env=env(), capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert r.stdout.strip() == ("True" if where == "alone" else "False"), r.stdout + r.stderr


def test_start_node_restores_the_mask_when_the_start_fails_and_delivers_a_held_signal(
        monkeypatch):  # fmt: skip
    from blimp_snn_ros.graph import conductor

    before = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    with pytest.raises(FileNotFoundError):
        conductor.start_node(["/nonexistent/blimp-snn-node"])
    assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == before
    # A SIGINT that comes while a child starts is held, then reaches this process.
    seen: list[int] = []
    real = subprocess.Popen

    def popen_signalled(*a, **k):
        # to this thread, which blocks it now: held (os.kill could pick another thread
        # of this process, rclpy's or numba's, which does not, and run the handler at once)
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
        held = list(seen)
        return real(*a, **k), held

    old = signal.signal(signal.SIGINT, lambda s, f: seen.append(s))
    try:
        monkeypatch.setattr(conductor.subprocess, "Popen", popen_signalled)
        child, held = conductor.start_node([sys.executable, "-c", "pass"])
        child.wait(timeout=30)
        time.sleep(0.05)  # (Python runs the handler between bytecodes)
    finally:
        signal.signal(signal.SIGINT, old)
    assert held == [] and seen == [signal.SIGINT]
    assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == before


def test_other_scripts_importing_a_node_keep_their_signal_handlers(tmp_path):
    script = tmp_path / "probe_script"
    script.write_text(textwrap.dedent("""\
        import signal
        before = signal.getsignal(signal.SIGINT)
        import blimp_snn_ros.nodes.setpoint
        print(signal.getsignal(signal.SIGINT) is before)
    """))
    r = subprocess.run([sys.executable, str(script)], env=env(), capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert r.stdout.strip() == "True", r.stdout + r.stderr


def test_run_takes_over_from_the_start_up_handler_and_restores_the_original(monkeypatch,
                                                                           tmp_path):
    main = sys.modules["__main__"]
    monkeypatch.setattr(main, "__file__", str(installed(tmp_path, "controller")), raising=False)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert startup.arm()
        assert signal.getsignal(signal.SIGINT) is not before[signal.SIGINT]
        stop = common._StopFlag()
        stop.install()
        stop.restore()
        for s, h in before.items():
            assert signal.getsignal(s) is h
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def test_an_unwritable_ros_log_folder_is_named_not_blamed_on_the_arguments():
    """HOME=/ (a container run with a --user the image does not know): rcl cannot create
    its log folder, and the node said "error: ROS arguments (--ros-args ...)": the
    arguments were fine."""
    exe = Path(sys.executable).parent / "controller"
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_LOG_DIR", "ROS_HOME")}
    env.update(HOME="/proc", ROS_DOMAIN_ID=str(DOMAIN_ID))
    p = subprocess.run([str(exe), "--ros-args", "-p", "mode:=pid"], env=env,
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert p.returncode == 2, p.stderr
    assert "cannot start ROS" in p.stderr and "ROS_LOG_DIR" in p.stderr, p.stderr
    assert "ROS arguments" not in p.stderr
