"""blimp_snn_ros.rcl_yaml types values as rcl does: checked against rcl itself."""

from __future__ import annotations

import math

import pytest

rclpy = pytest.importorskip("rclpy")

from blimp_snn_ros import rcl_yaml  # noqa: E402

TRICKY = [
    "1e-1", "1E0", "1.5e3", "-2.5E-3", "1.", ".5", "0.0", "0e5", "inf", "-inf", "Infinity",
    "nan", ".inf", "-.INF", "+.Inf", ".nan", ".NaN", "1e400", "-1e400", "1e-400", "1e-310",
    "0x1p3", "0x1.8p1", "0x1F", "017", "08", "0", "-5", "+7", "9223372036854775807",
    "9223372036854775808", "-9223372036854775809", "1" * 400, "1_000", "y", "Y", "yes",
    "on", "On", "ON", "true", "False", "off", "n", "NO", "null", "~", "fast", "0.5.1",
    "1e", "e3", "0x", "+", "-.", "1,5", "-0", "-0.0", "0x1p-1074", "0x0.8p-1022",
    "0x1.0000000000001p-1074", "0x1p2000", "nan(123)", "0x" + "0" * 70 + "1", "0" * 70 + "7",
    "\u00a05", "1e-100000000", "1e100000000", "0777", "+0x1A", "1" * 8000 + "x",
]  # fmt: skip


def _rcl_value(text: str):
    """What rclpy hands a node for ``-p x:=text`` (rcl's parser, then rclpy)."""
    ctx = rclpy.Context()
    rclpy.init(args=["t", "--ros-args", "-p", f"x:={text}"], context=ctx)
    try:
        node = rclpy.create_node("rcl_yaml_probe", context=ctx,
                                 automatically_declare_parameters_from_overrides=True)  # fmt: skip
        try:
            return node.get_parameter("x").value
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("text", TRICKY)
def test_a_plain_value_gets_rcl_s_type_and_value(text):
    want = _rcl_value(text)
    got = rcl_yaml.scalar(text)
    assert type(got) is type(want), (text, got, want)
    if isinstance(want, float) and math.isnan(want):
        assert math.isnan(got)
    else:
        assert got == want, (text, got, want)


def test_load_types_files_as_rcl_does(tmp_path):
    doc = rcl_yaml.load(
        "node:\n  ros__parameters:\n    a: 1e-1\n    b: [1, 2]\n    c: 'y'\n    d: !!str 3\n"
        "    e: ~\n    f: [0.5, 1e-3]\n    y: on\n"
    )
    want = {"a": 0.1, "b": [1, 2], "c": "y", "d": "3", "e": "~", "f": [0.5, 0.001], "y": True}
    assert doc == {"node": {"ros__parameters": want}}


def test_load_reads_utf16_with_its_byte_order_mark():
    assert rcl_yaml.load("x:\n  ros__parameters:\n    v: 2\n".encode("utf-16")) == {
        "x": {"ros__parameters": {"v": 2}}
    }


def test_load_all_reads_every_document_in_order_with_rcl_typing():
    text = "a:\n  ros__parameters:\n    v: 1e-1\n---\na:\n  ros__parameters:\n    v: on\n---\n"
    assert rcl_yaml.load_all(text) == [{"a": {"ros__parameters": {"v": 0.1}}},
                                       {"a": {"ros__parameters": {"v": True}}},
                                       None]  # (the empty document after the last ---)  # fmt: skip
    assert rcl_yaml.load_all("x: 2\n") == [{"x": 2}]
    assert rcl_yaml.load_all("") == []


def test_a_long_digit_run_is_typed_in_linear_time():
    """The float pattern reads each digit run one way: 100 kB of digits and a letter took
    minutes with a pattern that could split the run many ways."""
    import time

    t0 = time.perf_counter()
    assert rcl_yaml.scalar("1" * 100_000 + "x") == "1" * 100_000 + "x"
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize("text", ["!!bool 1", "!!timestamp x", "!!float 1", "|-\n  5\n"])
def test_tags_and_block_scalars_follow_rcl(text):
    """rcl types everything but a quoted or !!str scalar by its rules; PyYAML's own tag
    constructors raised KeyError / AttributeError on some."""
    assert rcl_yaml.load(f"x: {text}") == {"x": _rcl_value(text.split()[-1])}


def test_deep_nesting_raises_a_loader_error_not_a_crash():
    from blimp_snn_ros.common import param_sources

    deep = "[" * 600 + "]" * 600
    assert param_sources(["n", "--ros-args", "-p", f"a:={deep}"]) == [
        (f"-p a:={deep}", {"/**": {"a": deep}})
    ]
