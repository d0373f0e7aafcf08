"""``ROS_DOMAIN_ID``: the values Fast DDS (the pinned RMW) can take. No rclpy import, so the
CLI checks its ``--domain-id`` without loading ROS."""

from __future__ import annotations

MAX_DOMAIN_ID = 232
"""The largest ROS_DOMAIN_ID Fast DDS maps to valid UDP ports (7400 + 250 x id + ...)."""


def domain_id_problem(text: str) -> str | None:
    """Why a ``ROS_DOMAIN_ID`` value cannot work, or None (unset or empty: the default 0).
    Above 232 Fast DDS prints its own error and ends the process with exit 1 when the
    first node is made, naming no variable; that is caught here first."""
    text = text.strip()
    if not text or not text.isdigit():
        return None  # (not a number: rcl refuses it at init, as ROS arguments)
    return None if len(text) <= 3 and int(text) <= MAX_DOMAIN_ID else (
        f"{text}: need 0-{MAX_DOMAIN_ID} (Fast DDS's port range; ROS recommends 0-101)")
