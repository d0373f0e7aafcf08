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
