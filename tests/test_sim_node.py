"""The sim node: range as the lidar publishes it, /clock advancing, run-time forces."""

from __future__ import annotations

import math
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PointStamped  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import ReliabilityPolicy  # noqa: E402
from ros_harness import DOMAIN_ID  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState, Range  # noqa: E402

from blimp_snn_core.drivers import tfmini  # noqa: E402
from blimp_snn_ros.common import COMMAND_QOS, SENSOR_QOS  # noqa: E402
from blimp_snn_ros.nodes.sim import SimNode  # noqa: E402


class Rig:
    """The sim on wall time (it owns the clock) and a probe in the same namespace."""

    def __init__(self, **params) -> None:
        from rclpy.executors import SingleThreadedExecutor

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN_ID)
        ns = f"/sim{id(self)}"
        self.node = SimNode(context=self.ctx, namespace=ns, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])  # fmt: skip
        self.probe = rclpy.create_node("probe", namespace=ns, context=self.ctx)
        self.ranges: list[Range] = []
        self.clock: list[float] = []
        self.alt: list[float] = []
        self.probe.create_subscription(Range, "range", self.ranges.append, SENSOR_QOS)
        self.probe.create_subscription(
            Clock, "/clock", lambda m: self.clock.append(m.clock.sec + m.clock.nanosec * 1e-9), 10
        )
        self.probe.create_subscription(
            PointStamped, "sim/altitude", lambda m: self.alt.append(m.point.z), COMMAND_QOS
        )
        self.act = self.probe.create_publisher(JointState, "actuator_state", COMMAND_QOS)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(self.probe)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.005)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def rig(request):
    r = Rig(**getattr(request, "param", {}))
    yield r
    r.close()


def test_range_has_the_lidar_fields_frame_and_sensor_qos(rig):
    rig.spin(0.5)
    assert len(rig.ranges) > 5
    m = rig.ranges[-1]
    assert m.radiation_type == Range.INFRARED and m.header.frame_id == "lidar_link"
    assert m.field_of_view == pytest.approx(tfmini.FIELD_OF_VIEW_RAD)
    assert (m.min_range, m.max_range) == (pytest.approx(0.1), pytest.approx(12.0))
    assert m.variance == pytest.approx(0.01**2)
    assert 0.3 < m.range < 0.7  # starts at rest at 0.5 m
    info = rig.probe.get_publishers_info_by_topic(f"{rig.probe.get_namespace()}/range")
    assert [i.qos_profile.reliability for i in info] == [ReliabilityPolicy.BEST_EFFORT]
    assert info[0].qos_profile.durability == SENSOR_QOS.durability  # depth is not discovered


@pytest.mark.parametrize("rig", [{"real_time_factor": 4.0}], indirect=True)
def test_clock_advances_at_the_real_time_factor(rig):
    rig.spin(0.2)
    t0, w0 = rig.clock[-1], time.monotonic()
    rig.spin(1.0)
    rate = (rig.clock[-1] - t0) / (time.monotonic() - w0)
    assert all(b >= a for a, b in zip(rig.clock, rig.clock[1:], strict=False))
    assert 2.5 < rate < 4.5


@pytest.mark.parametrize("rig", [{"paused": True}], indirect=True)
def test_paused_holds_the_clock_until_unpaused(rig):
    rig.spin(0.3)
    assert rig.clock and set(rig.clock) == {0.0}
    assert rig.node.set_parameters([Parameter("paused", value=False)])[0].successful
    rig.spin(0.3)
    assert rig.clock[-1] > 0.1


@pytest.mark.parametrize("rig", [{"buoyancy": "neutral", "real_time_factor": 20.0}], indirect=True)
def test_buoyancy_change_at_run_time_takes_effect(rig):
    rig.spin(0.5)  # 10 s simulated, neutral and no thrust: drifts only with air currents
    assert abs(rig.alt[-1] - 0.5) < 0.1
    res = rig.node.set_parameters([Parameter("buoyancy", value="negative")])[0]
    assert res.successful
    rig.spin(0.5)
    assert rig.alt[-1] < 0.2  # 5 g heavy: sinks to the floor within seconds
    bad = rig.node.set_parameters([Parameter("buoyancy", value="helium")])[0]
    assert not bad.successful and "helium" in bad.reason


@pytest.mark.parametrize("rig", [{"real_time_factor": 20.0, "actuator_timeout_s": 10.0}],
                         indirect=True)  # one state must hold for the whole 8 s climb
def test_thrust_from_the_actuator_state_lifts_and_a_bad_message_is_ignored(rig):
    rig.act.publish(JointState(name=["servo"], position=[0.0]))  # no motor joint
    rig.act.publish(JointState(name=["servo", "motor"], position=[0.0, 0.0],
                               effort=[0.0, math.nan]))  # fmt: skip
    rig.act.publish(JointState(name=["servo", "motor"], position=[0.0, 0.0],
                               effort=[0.0, 3.3]))  # fmt: skip
    rig.spin(0.4)
    assert rig.node.bad_actuator_msgs == 2
    assert rig.alt[-1] > 1.0  # full up thrust


@pytest.mark.parametrize(
    "rig", [{"lockstep": True, "real_time_factor": 0.0, "lockstep_timeout_s": 5.0}],
    indirect=True,
)  # fmt: skip
def test_lockstep_timeout_set_at_run_time_takes_effect(rig):
    """``lockstep_timeout_s`` is a run-time parameter (docs/ros.md): a set used to be
    accepted while the tick kept waiting the start-up timeout. No controller answers
    here, so every tick is released by the timeout alone."""
    rig.spin(0.5)
    assert rig.node.lockstep_timeouts == 0  # (5 s: nothing released yet)
    res = rig.node.set_parameters([Parameter("lockstep_timeout_s", value=0.05)])[0]
    assert res.successful, res.reason
    rig.spin(1.0)
    assert rig.node.lockstep_timeout_s == 0.05 and rig.node.lockstep_timeouts >= 5


@pytest.mark.parametrize("h0", [5.0, 3.01])
def test_an_initial_altitude_outside_the_room_is_refused(h0):
    """The plant clamped it: a sim started at 5 m flew from the 3 m ceiling and its
    diagnostics said 3.0, without a word."""
    from blimp_snn_core.errors import ConfigError

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    try:
        with pytest.raises(ConfigError, match=r"^initial_altitude_m: .* outside the room"):
            SimNode(context=ctx, parameter_overrides=[Parameter("initial_altitude_m", value=h0)])
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("factor", [1e-12, 1e-300, 5e-4])
def test_a_real_time_factor_too_small_to_pace_is_refused_and_the_clock_runs_on(rig, factor):
    """1e-12 (inside the declared 0-100) was taken: the step's wall period overflowed rcl's
    nanoseconds, the old timer was already destroyed, and /clock stopped for good while
    the diagnostics said OK. Refused now; the sim keeps running, and later changes work."""
    res = rig.node.set_parameters([Parameter("real_time_factor", value=factor)])[0]
    assert not res.successful and "below 0.001" in res.reason, res.reason
    rig.spin(0.3)
    n = len(rig.clock)
    assert rig.node.set_parameters([Parameter("real_time_factor", value=2.0)])[0].successful
    rig.spin(0.5)
    assert len(rig.clock) > n + 5 and rig.node.real_time_factor == 2.0


def test_the_blimp_files_default_preset_is_flown_with_the_shipped_sim_yaml(tmp_path):
    """params/sim.yaml said ``buoyancy: negative``, and the ROS loop passes it to every sim:
    a blimp file whose default is another preset flew -5 g (its own default unread), and a
    file without a 'negative' preset stopped the sim at start."""
    import yaml

    from blimp_snn_core.plants.params import GRAM_FORCE_N
    from blimp_snn_core.resources import param_file

    shipped = yaml.safe_load(param_file("sim.yaml").read_text())["sim"]["ros__parameters"]
    doc = yaml.safe_load(param_file("blimp.yaml").read_text())
    doc["buoyancy"] = {"default": "heavy", "presets": {"heavy": {"net_buoyancy_g": -15.0}}}
    mine = tmp_path / "heavy.yaml"
    mine.write_text(yaml.safe_dump(doc))
    rig = Rig(buoyancy=shipped["buoyancy"], params_file=str(mine))
    try:
        assert rig.node.blimp.net_buoyancy_n == pytest.approx(-15.0 * GRAM_FORCE_N)
    finally:
        rig.close()
