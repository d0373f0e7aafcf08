"""``ROS_DOMAIN_ID``: the values Fast DDS (the pinned RMW) can take. No rclpy import, so the
CLI checks its ``--domain-id`` without loading ROS."""

from __future__ import annotations

from blimp_snn_ros.rcl_yaml import c_integer  # (C's integer reading; no rclpy there either)

MAX_DOMAIN_ID = 232
"""The largest ROS_DOMAIN_ID Fast DDS maps to valid UDP ports (7400 + 250 x id + ...)."""


def domain_id_problem(text: str) -> str | None:
    """Why a ``ROS_DOMAIN_ID`` value cannot work, or None.

    Read as rcl reads it (``strtoul(value, &end, 0)``: the leading number, in C's bases,
    so ``0x1F4`` is 500, ``0400`` is 256, ``300abc`` is 300 and ``-1`` wraps to the
    largest). Above 232 Fast DDS prints its own error and ends the process with exit 1
    when the first node is made, naming no variable; that is caught here first. Unset,
    empty or not a number: None (rcl itself refuses text that does not start a number).
    """
    read = c_integer(text)
    if read is None:
        return None
    value, end = read
    if value is not None and 0 <= value <= MAX_DOMAIN_ID:
        return None
    shown = text.strip() if len(text.strip()) <= 40 else text.strip()[:40] + "..."
    return (f"{shown}: need 0-{MAX_DOMAIN_ID} (Fast DDS's port range; ROS recommends 0-101)"
            + ("" if text.strip() == text[:end].strip() or value is None
               else f"; rcl reads it as {value}"))
