"""The onboard step: allocation-free per tick, and the modes build the right controllers."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from blimp_snn_core.controllers import SumController, build_controller
from blimp_snn_core.errors import ConfigError, ControllerFileError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.pid import PID
from blimp_snn_core.snn import SNN
from blimp_snn_core.spec import NetSpec


def write_net(tmp_path, kind: str, hidden: str, seed: int = 0, dt: float = 0.1):
    spec = NetSpec.for_net(kind, hidden)
    cf = ControllerFile(kind, spec, spec.random(np.random.default_rng(seed)), dt)
    return cf.save(tmp_path / f"{kind}_{hidden}_{seed}.json")


@pytest.mark.parametrize("hidden", ["lif", "iwta", "rlif", "riwta"])
def test_step_allocates_no_arrays(hidden):
    spec = NetSpec.for_net("pd", hidden)
    net = SNN(spec, spec.unflatten(spec.random(np.random.default_rng(1))))
    errors = np.random.default_rng(2).normal(0, 0.5, 500).tolist()
    for e in errors[:10]:
        net.step(e)
    tracemalloc.start()
    base, _ = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    for e in errors:
        net.step(e)
    cur, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # One 40-element float64 array is 320 bytes of data alone; scalars are ~32 bytes.
    assert peak - base < 200, f"step allocated {peak - base} bytes at peak"
    assert cur - base < 200


def test_snn_full_sums_both_nets_and_saturates(tmp_path):
    pd_file, i_file = write_net(tmp_path, "pd", "lif"), write_net(tmp_path, "i", "iwta")
    ctl = build_controller("snn_full", pd_file=pd_file, i_file=i_file)
    pd_net = ControllerFile.load(pd_file).build()
    i_net = ControllerFile.load(i_file).build()
    for e in np.linspace(-1.5, 1.5, 60):
        u = ctl.step(e)
        expected = pd_net.step(e) + i_net.step(e)
        assert u == pytest.approx(min(max(expected, -3.3), 3.3))
        assert set(ctl.terms) == {"snn_pd", "snn_i"}
        assert ctl.terms["snn_pd"] + ctl.terms["snn_i"] == pytest.approx(expected)


def test_pd_snn_i_is_classic_pd_plus_spiking_integral(tmp_path):
    ctl = build_controller("pd_snn_i", i_file=write_net(tmp_path, "i", "iwta"))
    assert isinstance(ctl, SumController)
    ctl.step(0.2)
    assert set(ctl.terms) == {"p", "d", "snn_i"}
    assert ctl.terms["p"] == pytest.approx(2.97 * 0.2)


def test_pid_and_pd_modes_use_the_reference_gains():
    pid = build_controller("pid")
    assert isinstance(pid, PID)
    assert set(pid.terms) == {"p", "i", "d"}
    assert set(build_controller("pd").terms) == {"p", "d"}


def test_unknown_mode_names_the_value():
    with pytest.raises(ConfigError, match=r"'bogus' is not one of pid, pd, snn_pd"):
        build_controller("bogus")


def test_integral_file_in_the_pd_slot_is_refused(tmp_path):
    with pytest.raises(ControllerFileError, match=r"needs a 'pd' net"):
        build_controller("snn_pd", pd_file=write_net(tmp_path, "i", "iwta"))


def test_net_trained_for_another_rate_is_refused(tmp_path):
    with pytest.raises(ControllerFileError, match=r"dt = 0.05"):
        build_controller("snn_pd", pd_file=write_net(tmp_path, "pd", "lif", dt=0.05))


def test_missing_controller_file_names_it(tmp_path):
    with pytest.raises(ControllerFileError, match=r"absent.json: file not found"):
        build_controller("snn_pd", pd_file=tmp_path / "absent.json")


def test_reset_makes_a_run_repeatable(tmp_path):
    ctl = build_controller(
        "snn_full",
        pd_file=write_net(tmp_path, "pd", "lif"),
        i_file=write_net(tmp_path, "i", "iwta"),
    )
    errors = np.random.default_rng(5).normal(0, 0.4, 100)
    first = [ctl.step(e) for e in errors]
    ctl.reset()
    assert [ctl.step(e) for e in errors] == first


@pytest.mark.parametrize("pd_hidden", ["lif", "iwta", "rlif", "riwta"])
@pytest.mark.parametrize("i_hidden", ["lif", "iwta", "riwta"])
@pytest.mark.parametrize("connectivity", ["pair", "full"])
def test_stacked_nets_equal_separate_nets_bit_for_bit(pd_hidden, i_hidden, connectivity):
    from blimp_snn_core.snn import StackedSNN

    rng = np.random.default_rng(hash((pd_hidden, i_hidden, connectivity)) % 2**32)
    specs = [NetSpec.for_net("pd", pd_hidden, connectivity), NetSpec.for_net("i", i_hidden)]
    xs = [s.random(rng) for s in specs]
    alone = [SNN(s, s.unflatten(x)) for s, x in zip(specs, xs, strict=True)]
    stack = StackedSNN([SNN(s, s.unflatten(x)) for s, x in zip(specs, xs, strict=True)])
    errors = np.repeat(rng.uniform(-1, 1, 15), 20) + rng.normal(0, 0.05, 300)
    for _ in range(2):
        for e in errors:
            ys = [n.step(e) for n in alone]
            total = stack.step(e)
            assert stack.outputs == ys and total == (0.0 + ys[0]) + ys[1]
            assert np.array_equal(stack.s_hid, np.concatenate([n.s_hid for n in alone]))
        for n in alone:
            n.reset()
        stack.reset()


def test_snn_full_equals_the_sum_of_one_controller_per_net(tmp_path):
    from blimp_snn_core.controllers import SpikingController

    pd_file, i_file = write_net(tmp_path, "pd", "riwta"), write_net(tmp_path, "i", "iwta")
    fused = build_controller("snn_full", pd_file=pd_file, i_file=i_file)
    parts = [SpikingController(ControllerFile.load(f).build(), t)
             for f, t in ((pd_file, "snn_pd"), (i_file, "snn_i"))]  # fmt: skip
    separate = SumController(parts, 3.3)
    for e in np.random.default_rng(3).normal(0, 0.6, 400):
        assert fused.step(e) == separate.step(e)
        assert fused.terms == separate.terms


def test_stacked_step_allocates_no_arrays(tmp_path):
    ctl = build_controller("snn_full", pd_file=write_net(tmp_path, "pd", "riwta"),
                           i_file=write_net(tmp_path, "i", "iwta"))  # fmt: skip
    errors = np.random.default_rng(2).normal(0, 0.5, 500).tolist()
    for e in errors[:10]:
        ctl.step(e)
    tracemalloc.start()
    base, _ = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    for e in errors:
        ctl.step(e)
    cur, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak - base < 200, f"step allocated {peak - base} bytes at peak"
    assert cur - base < 200
