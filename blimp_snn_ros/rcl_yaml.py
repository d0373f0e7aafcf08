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

A quoted or ``!!str``-tagged scalar is a string; any other (a block scalar, another tag)
goes through the rules as rcl does. Sequences and mappings hold them; keys stay text.
"""

from __future__ import annotations

import math
import re
import sys
from fractions import Fraction
from typing import Any

import yaml

__all__ = ["c_integer", "load", "load_all", "scalar"]

TRUE = frozenset("Y y yes Yes YES true True TRUE on On ON".split())
FALSE = frozenset("N n no No NO false False FALSE off Off OFF".split())
DOT_NAN = frozenset(".nan .NaN .NAN".split())
DOT_INF = frozenset(f"{s}{w}" for s in ("", "+", "-") for w in (".inf", ".Inf", ".INF"))
INT64 = (-(2**63), 2**63 - 1)
_PLAIN = "tag:blimp-snn,2026:rcl-untagged"
_STR = "tag:yaml.org,2002:str"
_WS = " \t\n\v\f\r"  # (C's isspace: strtoll and strtod skip these, not Unicode spaces)
_C_INT = re.compile(r"[ \t\n\v\f\r]*([+-]?)(?:0[xX]([0-9a-fA-F]+)|(0[0-7]*)|([1-9][0-9]*))")
_STRTOD_DEC = re.compile(
    r"[ \t\n\v\f\r]*[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
    r"|inf(?:inity)?|nan(?:\([0-9A-Za-z_]*\))?)",
    re.IGNORECASE,
)  # (each digit run read one way only: no backtracking over a long run)
_STRTOD_HEX = re.compile(r"[ \t\n\v\f\r]*[+-]?0[xX](?:[0-9a-fA-F]+(?:\.[0-9a-fA-F]*)?"
                         r"|\.[0-9a-fA-F]+)(?:[pP][+-]?[0-9]+)?")  # fmt: skip


def c_integer(text: str) -> tuple[int | None, int] | None:
    """The integer C's ``strtoll`` / ``strtoul`` with base 0 read at the start of ``text``
    (C's whitespace, a sign, then ``0x`` hex, ``0`` octal or decimal): ``(value, chars
    read)``; the value is None past 24 significant digits (beyond any 64-bit integer, and
    no huge ``int()``); None when no number starts the text."""
    m = _C_INT.match(text)
    if m is None:
        return None
    sign, hex_digits, octal, decimal = m.groups()
    if len((hex_digits or octal or decimal).lstrip("0")) > 24:
        return None, m.end()
    value = int(hex_digits, 16) if hex_digits else int(octal, 8) if octal else int(decimal)
    return (-value if sign == "-" else value), m.end()


def _strtoll(text: str) -> int | None:
    read = c_integer(text)
    if read is None or read[1] != len(text) or read[0] is None:
        return None  # (not the whole text, or ERANGE)
    return read[0] if INT64[0] <= read[0] <= INT64[1] else None


def _strtod(text: str) -> float | None:
    body = text.strip(_WS)
    sign = -1.0 if body.startswith("-") else 1.0
    bare = body.lstrip("+-")
    if _STRTOD_DEC.fullmatch(text):
        if bare[:3].lower() == "nan":
            return math.nan
        if bare[:3].lower() == "inf":
            return sign * math.inf
        mantissa, _, exp = bare.replace("E", "e").partition("e")
        if abs(int(exp or "0")) > 100_000:  # (no 10**10**8 for Fraction to build)
            return None if mantissa.strip("0.") else sign * 0.0
        exact = Fraction(bare)
    elif _STRTOD_HEX.fullmatch(text):
        mantissa, _, exp = bare[2:].replace("P", "p").partition("p")
        whole, _, frac = mantissa.partition(".")
        exact = Fraction(int(whole + frac or "0", 16), 16 ** len(frac))
        shift = int(exp or "0")
        if abs(shift) > 100_000:
            return None if exact else sign * 0.0  # (far out of range either way)
        exact *= Fraction(2) ** shift
    else:
        return None
    try:
        value = float(exact)
    except OverflowError:
        return None  # overflow: ERANGE
    if exact and abs(value) < sys.float_info.min and Fraction(value) != exact:
        return None  # underflow, inexact (glibc's ERANGE: to a subnormal or to zero)
    return sign * value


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
    """Marks every scalar without an explicit tag, plain, quoted or block, for rcl's rules."""

    def resolve(self, kind: type, value: str, implicit: tuple[bool, bool]) -> str:
        if kind is yaml.ScalarNode:
            return _PLAIN
        return super().resolve(kind, value, implicit)


def _build(node: yaml.Node) -> Any:
    """rcl's reading: a quoted or ``!!str`` scalar is text; any other scalar (plain, block,
    another tag) goes through its rules; sequences and mappings hold them; keys are text."""
    if isinstance(node, yaml.ScalarNode):
        if node.style in ("'", '"') or node.tag == _STR:
            return node.value
        if node.value == "" and node.style is None:
            return None  # (rcl: "No value": it refuses the file before we read it)
        return scalar(node.value)
    if isinstance(node, yaml.SequenceNode):
        return [_build(n) for n in node.value]
    if isinstance(node, yaml.MappingNode):
        return {str(k.value): _build(v) for k, v in node.value}
    raise yaml.YAMLError(f"unexpected YAML node {type(node).__name__}")


def load(source: str | bytes) -> Any:
    """One YAML document (text, or bytes in any encoding libyaml detects: UTF-8, or UTF-16
    with its byte order mark), with rcl's typing of plain scalars. Raises yaml.YAMLError."""
    loader = _Loader(source)
    try:
        node = loader.get_single_node()
        return None if node is None else _build(node)
    finally:
        loader.dispose()


def load_all(source: str | bytes) -> list[Any]:
    """Every document of a YAML stream, in order, typed as :func:`load` types one.

    Why: rcl reads every document of a params file (``---`` between them), a later
    document's value over an earlier one's, so a check of the values must see them all."""
    loader = _Loader(source)
    try:
        docs = []
        while loader.check_node():
            node = loader.get_node()
            docs.append(None if node is None else _build(node))
        return docs
    finally:
        loader.dispose()
