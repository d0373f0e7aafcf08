"""YAML read the way rcl types parameter values, for checking what rcl will hand a node.

rcl's parser (``rcl_yaml_param_parser``, ``get_value`` in ``parse.c``) types each value by
its own rules, not YAML 1.1's, which PyYAML follows. Where they differ, a check built on
PyYAML misreads what the node will get: ``1e-1`` is a double to rcl and a string to
PyYAML (whose floats need a dot), ``y`` and ``on`` are bools to both but ``null`` and
``~`` are strings to rcl. The rules, in rcl's order, for a plain (unquoted, untagged)
scalar:

1. ``Y y yes Yes YES true True TRUE on On ON`` -> true; ``N n no No NO false False FALSE
   off Off OFF`` -> false;
2. an integer if ``strtoll(value, 0)`` takes the whole text without overflow (so
   ``0x1F`` is 31 and ``017`` is 15, octal);
3. a double if it is one of ``.nan .NaN .NAN`` and ``[+-].inf .Inf .INF``, or if
   ``strtod`` takes the whole text without a range error (``1e-1``, ``inf``, ``nan``,
   ``0x1p3``; ``1e400`` overflows and stays a string);
4. otherwise a string.

A quoted or ``!!str``-tagged scalar is a string. Sequences and mappings are built as
PyYAML builds them, with this typing of their scalars; mapping keys stay text.
"""

from __future__ import annotations

import math
import re
import sys
from typing import Any

import yaml

__all__ = ["load", "scalar"]

TRUE = frozenset("Y y yes Yes YES true True TRUE on On ON".split())
FALSE = frozenset("N n no No NO false False FALSE off Off OFF".split())
DOT_NAN = frozenset(".nan .NaN .NAN".split())
DOT_INF = frozenset(f"{s}{w}" for s in ("", "+", "-") for w in (".inf", ".Inf", ".INF"))
INT64 = (-(2**63), 2**63 - 1)
_PLAIN = "tag:blimp-snn,2026:rcl-plain"
_STRTOLL = re.compile(r"\s*([+-]?)(?:0[xX]([0-9a-fA-F]+)|(0[0-7]*)|([1-9][0-9]*))")
_STRTOD_DEC = re.compile(
    r"\s*[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf(?:inity)?|nan)",
    re.IGNORECASE,
)
_STRTOD_HEX = re.compile(r"\s*[+-]?0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)"
                         r"(?:[pP][+-]?[0-9]+)?")  # fmt: skip


def _strtoll(text: str) -> int | None:
    m = _STRTOLL.fullmatch(text)
    if m is None:
        return None
    sign, hex_digits, octal, decimal = m.groups()
    digits = hex_digits or octal or decimal
    if len(digits) > 64:  # (far past int64 in any base: ERANGE, and no huge int() either)
        return None
    value = int(hex_digits, 16) if hex_digits else int(octal, 8) if octal else int(decimal)
    value = -value if sign == "-" else value
    return value if INT64[0] <= value <= INT64[1] else None


def _strtod(text: str) -> float | None:
    body = text.strip()
    if _STRTOD_DEC.fullmatch(text):
        value = float(body)
        mantissa = re.split("[eE]", body.lstrip("+-"))[0]
        if math.isinf(value) and not mantissa.lower().startswith("inf"):
            return None  # overflow: ERANGE
    elif _STRTOD_HEX.fullmatch(text):
        value = float.fromhex(body if re.search("[pP]", body) else body + "p0")
        mantissa = re.split("[pP]", body.lstrip("+-"))[0][2:]
        if math.isinf(value):
            return None  # overflow: ERANGE
    else:
        return None
    if abs(value) < sys.float_info.min and re.search("[1-9a-fA-F]", mantissa) \
            and not mantissa.lower().startswith(("inf", "nan")):  # fmt: skip
        return None  # underflow (to a subnormal or to zero): ERANGE
    return value


def scalar(text: str) -> bool | int | float | str:
    """A plain scalar as rcl types it (see the module docstring)."""
    if text in TRUE:
        return True
    if text in FALSE:
        return False
    as_int = _strtoll(text)
    if as_int is not None:
        return as_int
    if text in DOT_NAN:
        return math.nan
    if text in DOT_INF:
        return -math.inf if text.startswith("-") else math.inf
    as_float = _strtod(text)
    return as_float if as_float is not None else text


class _Loader(yaml.SafeLoader):
    """Marks plain scalars instead of resolving them by YAML 1.1's rules."""

    def resolve(self, kind: type, value: str, implicit: tuple[bool, bool]) -> str:
        if kind is yaml.ScalarNode and implicit[0]:
            return _PLAIN
        return super().resolve(kind, value, implicit)


def _build(loader: _Loader, node: yaml.Node) -> Any:
    if isinstance(node, yaml.ScalarNode):
        if node.tag == _PLAIN:
            return None if node.value == "" else scalar(node.value)
        return loader.construct_object(node, deep=True)
    if isinstance(node, yaml.SequenceNode):
        return [_build(loader, n) for n in node.value]
    if isinstance(node, yaml.MappingNode):
        return {str(k.value): _build(loader, v) for k, v in node.value}
    return loader.construct_object(node, deep=True)


def load(source: str | bytes) -> Any:
    """One YAML document (text, or bytes in any encoding libyaml detects: UTF-8, or UTF-16
    with its byte order mark), with rcl's typing of plain scalars. Raises yaml.YAMLError."""
    loader = _Loader(source)
    try:
        node = loader.get_single_node()
        return None if node is None else _build(loader, node)
    finally:
        loader.dispose()
