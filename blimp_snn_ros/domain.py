"""``ROS_DOMAIN_ID``: the values Fast DDS (the pinned RMW) can take. No rclpy import, so the
CLI checks its ``--domain-id`` without loading ROS."""

from __future__ import annotations

import re

MAX_DOMAIN_ID = 232
"""The largest ROS_DOMAIN_ID Fast DDS maps to valid UDP ports (7400 + 250 x id + ...)."""
_STRTOUL = re.compile(r"[ \t\n\v\f\r]*([+-]?)(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")


def domain_id_problem(text: str) -> str | None:
    """Why a ``ROS_DOMAIN_ID`` value cannot work, or None.

    Read as rcl reads it (``strtoul(value, &end, 0)``: the leading number, in C's bases,
    so ``0x1F4`` is 500, ``0400`` is 256, ``300abc`` is 300 and ``-1`` wraps to the
    largest). Above 232 Fast DDS prints its own error and ends the process with exit 1
    when the first node is made, naming no variable; that is caught here first. Unset,
    empty or not a number: None (rcl itself refuses text that does not start a number).
    """
    m = _STRTOUL.match(text)
    if m is None:
        return None
    sign, digits = m.groups()
    body = digits[2:] if digits[:2].lower() == "0x" else digits
    if len(body.lstrip("0")) > 24:
        value = None  # (far beyond any domain)
    else:
        base = 16 if digits[:2].lower() == "0x" else 8 if digits.startswith("0") else 10
        value = int(body or "0", base)
    if value is not None and (value == 0 or (sign != "-" and value <= MAX_DOMAIN_ID)):
        return None
    shown = text.strip() if len(text.strip()) <= 40 else text.strip()[:40] + "..."
    return (f"{shown}: need 0-{MAX_DOMAIN_ID} (Fast DDS's port range; ROS recommends 0-101)"
            + ("" if text.strip() == m.group(0).strip() or value is None
               else f"; rcl reads it as {value if sign != '-' else -value}"))
