"""Controller file: exact round trip, and every bad file gives a message naming file and field."""

from __future__ import annotations

import json

import numpy as np
import pytest

from blimp_snn_core.errors import ControllerFileError
from blimp_snn_core.netfile import ControllerFile
from blimp_snn_core.spec import NetSpec


def make(kind: str = "i", hidden: str = "iwta") -> ControllerFile:
    spec = NetSpec.for_net(kind, hidden)
    values = spec.random(np.random.default_rng(3))
    prov = {"dataset": "unit-test", "generations": 0, "seed": 3, "test_loss": 1.25}
    return ControllerFile(kind, spec, values, 0.1, prov)


def test_round_trip_is_exact_and_keeps_structure_and_provenance(tmp_path):
    cf = make()
    path = cf.save(tmp_path / "net.json")
    back = ControllerFile.load(path)
    np.testing.assert_array_equal(back.values, cf.values)
    assert back.spec == cf.spec
    assert back.spec.block("dec_tau_mem").high == 0.3
    assert back.net == "i" and back.dt == 0.1
    assert back.provenance["seed"] == 3 and back.provenance["test_loss"] == 1.25
    assert back.provenance["software"].startswith("blimp-snn")
    e = np.linspace(-1, 1, 50)
    a, b = cf.build(), back.build()
    assert [a.step(x) for x in e] == [b.step(x) for x in e]


def edit(doc: dict, change) -> dict:
    change(doc)
    return doc


def set_path(keys, value):
    def change(doc):
        d = doc
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value

    return change


def delete(keys):
    def change(doc):
        d = doc
        for k in keys[:-1]:
            d = d[k]
        del d[keys[-1]]

    return change


BAD = {
    "wrong format": (set_path(["format"], "pickle"), "format"),
    "newer version": (set_path(["version"], 99), "version"),
    "unknown net kind": (set_path(["net"], "pid"), "net"),
    "bad dt": (set_path(["dt"], -0.1), "dt"),
    # (read as volts whatever it said: a net trained in the PID's +-10 motor units flew 3.3x)
    "output in motor units": (set_path(["output_unit"], "motor"), "output_unit"),
    "output in mV": (set_path(["output_unit"], "mV"), "output_unit"),
    "missing parameters": (delete(["parameters"]), "parameters"),
    "missing one parameter": (delete(["parameters", "hid_w_th"]), "parameters.hid_w_th"),
    "unknown parameter": (set_path(["parameters", "hid_w_rec"], [[0.0]]), "parameters.hid_w_rec"),
    "wrong shape": (set_path(["parameters", "enc_w"], [0.1, 0.2]), "parameters.enc_w"),
    "not numbers": (set_path(["parameters", "enc_b"], ["a"] * 20), "parameters.enc_b"),
    "out of bounds": (set_path(["parameters", "enc_theta"], [11.0] * 40), "parameters.enc_theta"),
    "decoder beyond integral bound": (
        set_path(["parameters", "dec_tau_mem"], [0.9]),
        "parameters.dec_tau_mem",
    ),
    "unknown hidden type": (set_path(["spec", "hidden"], "gru"), "spec.hidden"),
    "bad bounds": (set_path(["spec", "bounds", "enc_w"], [2.0]), "spec.bounds.enc_w"),
    "odd sizes": (set_path(["spec", "n_enc"], 41), "spec.n_enc"),
    "provenance not object": (set_path(["provenance"], [1]), "provenance"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_file_message_names_file_and_field(tmp_path, case):
    change, field = BAD[case]
    doc = edit(make().to_dict(), change)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ControllerFileError) as exc:
        ControllerFile.load(path)
    assert exc.value.field == field
    assert str(path) in str(exc.value) and field in str(exc.value)


def test_nan_in_file_is_rejected(tmp_path):
    text = json.dumps(make().to_dict()).replace('"enc_w": [', '"enc_w": [NaN, ', 1)
    path = tmp_path / "nan.json"
    path.write_text(text)
    with pytest.raises(ControllerFileError, match=r"not valid JSON.*NaN"):
        ControllerFile.load(path)


def test_missing_file(tmp_path):
    with pytest.raises(ControllerFileError, match=r"nope.json: file not found"):
        ControllerFile.load(tmp_path / "nope.json")


def test_truncated_file(tmp_path):
    path = tmp_path / "cut.json"
    path.write_text(json.dumps(make().to_dict())[:500])
    with pytest.raises(ControllerFileError, match=r"cut.json: not valid JSON"):
        ControllerFile.load(path)


def test_binary_garbage(tmp_path):
    path = tmp_path / "garbage.json"
    path.write_bytes(b"\x80\x81\xff" * 10)
    with pytest.raises(ControllerFileError, match=r"garbage.json"):
        ControllerFile.load(path)


def test_non_object_top_level(tmp_path):
    path = tmp_path / "list.json"
    path.write_text("[1, 2]")
    with pytest.raises(ControllerFileError, match=r"top level"):
        ControllerFile.load(path)


def test_save_refuses_out_of_bounds_values(tmp_path):
    cf = make()
    cf.values[0] = 5.0  # enc_w bound is [-2, 2]
    with pytest.raises(ControllerFileError, match=r"parameters.enc_w"):
        cf.save(tmp_path / "x.json")
    assert not (tmp_path / "x.json").exists()


def test_file_records_the_neuron_conventions_and_the_threshold_floor(tmp_path):
    doc = json.loads(make().save(tmp_path / "net.json").read_text())
    assert doc["version"] == 2
    assert doc["conventions"]["threshold_floor"] == 0.05
    assert "s_{t-1} * theta_{t-1}" in doc["conventions"]["soft_reset"]
    assert "tau_dec * y_{t-1}" in doc["conventions"]["decoder"]


def test_format_1_file_is_refused_naming_the_upgrade_command(tmp_path):
    doc = make().to_dict()
    doc["version"] = 1
    del doc["conventions"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(doc))
    with pytest.raises(ControllerFileError, match=r"old\.json.*version.*netfile upgrade"):
        ControllerFile.load(old)


def test_upgrade_keeps_a_format_1_net_behaviour_exactly_without_a_floor(tmp_path):
    """A format-1 IWTA net whose thresholds go negative runs the same after the upgrade."""
    from blimp_snn_core.netfile import upgrade

    spec = NetSpec("iwta", "pair", 4, 4, theta_floor=None)
    rng = np.random.default_rng(0)
    values = spec.random(rng)
    p = spec.unflatten(values)
    p["hid_w_th"][:] = -1.0  # every input spike pulls the thresholds down: below 0 soon
    p["hid_tau_th"][:] = 0.99
    p["enc_b"][:], p["enc_theta"][:], p["hid_theta"][:] = 1.0, 0.2, 0.5  # encoders fire a lot
    cf = ControllerFile("pd", spec, spec.flatten(p), 0.1)
    doc = cf.to_dict()
    doc["version"] = 1
    del doc["conventions"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(doc))
    back = ControllerFile.load(upgrade(old, tmp_path / "new.json"))
    assert back.spec.theta_floor is None
    e = np.sin(np.linspace(0, 20, 300))
    a, b = cf.build(), back.build()
    ya, yb, lowest = [], [], np.inf
    for x in e:
        ya.append(a.step(x))
        yb.append(b.step(x))
        lowest = min(lowest, b.th_hid.min())
    assert ya == yb
    assert lowest < 0  # the old convention really is unclamped


@pytest.mark.parametrize(
    "change, field",
    [
        (delete(["conventions"]), "conventions"),
        (set_path(["conventions", "decoder"], "y_t = W_d . s_t"), "conventions.decoder"),
        (delete(["conventions", "threshold_floor"]), "conventions.threshold_floor"),
        (set_path(["conventions", "threshold_floor"], -1.0), "conventions.threshold_floor"),
    ],
)
def test_missing_or_foreign_conventions_are_refused_naming_the_field(tmp_path, change, field):
    path = tmp_path / "net.json"
    path.write_text(json.dumps(edit(make().to_dict(), change)))
    with pytest.raises(ControllerFileError, match=field.replace(".", r"\.")):
        ControllerFile.load(path)


def test_inspect_json_of_a_net_slower_than_its_pulse_reads_is_strict_json(tmp_path):
    """A 1 s net: the pulse read 0.5 s after was an empty mean (NaN, a numpy warning) and
    ``--json`` wrote a bare NaN that strict parsers refuse. Now every read covers at least
    one tick and the file is strict JSON (a null where a figure is undefined)."""
    import warnings

    from blimp_snn_ros.cli import main

    doc = make().to_dict()
    doc["dt"] = 1.0
    net, out = tmp_path / "dt1.json", tmp_path / "report.json"
    net.write_text(json.dumps(doc))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        main(["inspect", str(net), "--json", str(out)])
    text = out.read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the report"))
