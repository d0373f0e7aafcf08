"""``blimp-snn replay``: republish a recorded run over ROS 2 with its timing and ``/clock``.

What is published, and with which QoS and timing, is planned ROS-free in
:mod:`blimp_snn_core.records.replay` (its module doc has the rules); this command loads the
recording, opens a :class:`~blimp_snn_ros.graph.conductor.Conductor` (private context and
the record-only SIGINT/SIGTERM handling every conducted graph uses), creates the
:class:`~blimp_snn_ros.nodes.replay.ReplayNode` in it and plays the events. SIGINT /
SIGTERM stop the replay between messages and exit 0.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", type=Path, metavar="RUN.mcap", help="recorded run")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (2: twice as fast)")
    p.add_argument(
        "--topics", nargs="+", default=None, metavar="TOPIC",
        help="replay only these (leading slash optional; default: all recorded topics)",
    )  # fmt: skip
    p.add_argument("--loop", action="store_true", help="start over at the end, until stopped")
    p.add_argument("--no-clock", action="store_true", help="do not publish /clock from log time")
    p.add_argument(
        "--clock-period", type=float, default=0.01,
        help="/clock interval between messages, s of recording time (default 0.01)",
    )  # fmt: skip
    p.add_argument(
        "--delay", type=float, default=1.0,
        help="wall seconds to wait for subscribers before the first message (default 1)",
    )  # fmt: skip
    p.add_argument(
        "--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[],
        help="the rest goes to ROS (remaps, e.g. --ros-args -r /range:=/replayed/range)",
    )  # fmt: skip




MIN_CLOCK_PERIOD_S = 1e-4
"""The shortest /clock interval a replay accepts (10 kHz of recording time; 1e-300 sent
clocks without end)."""
MAX_DELAY_S = 3600.0
"""The longest wait for subscribers a replay accepts (an hour: more is a typo)."""


def run(args: argparse.Namespace) -> int:
    from blimp_snn_core.records.replay import (
        CLOCK,
        SLICE_S,
        ReplayError,
        events,
        load_recording,
        play,
    )
    from blimp_snn_ros.graph.conductor import Conductor
    from blimp_snn_ros.nodes.replay import ReplayNode

    if not (args.rate > 0 and math.isfinite(args.rate)):
        raise ReplayError(f"--rate {args.rate}: must be a positive number")
    if not MIN_CLOCK_PERIOD_S <= args.clock_period <= MAX_DELAY_S:  # (also refuses nan)
        raise ReplayError(f"--clock-period {args.clock_period}: must be "
                          f"{MIN_CLOCK_PERIOD_S:g}-{MAX_DELAY_S:g} s")  # fmt: skip
    if not 0.0 <= args.delay <= MAX_DELAY_S:  # (also refuses nan)
        raise ReplayError(f"--delay {args.delay}: must be 0-{MAX_DELAY_S:g} s")
    rec = load_recording(args.recording, args.topics)
    if rec.damage:
        print(f"{rec.path}: WARNING: {rec.damage}", flush=True)
    for note in rec.notes:
        print(f"{rec.path}: WARNING: {note}", flush=True)
    items = rec.items
    if not args.no_clock:
        items = [m for m in items if m.topic != CLOCK]
        if not items:
            raise ReplayError(f"{rec.path}: only /clock was recorded; use --no-clock to replay it")
    ros_args = ["blimp-snn-replay", "--ros-args", *args.ros_args] if args.ros_args else None
    with Conductor("replay_conductor", args=ros_args) as graph:
        topics = {t: rec.types[t] for t in dict.fromkeys(m.topic for m in items)}
        node = ReplayNode(topics, {t: rec.qos[t] for t in topics}, clock=not args.no_clock,
                          context=graph.context)  # fmt: skip
        try:
            span = (items[-1].log_ns - items[0].log_ns) * 1e-9
            print(
                f"replaying {len(items)} messages on {len(topics)} topics from {rec.path} "
                f"({span:.1f} s of recording at {args.rate:g}x"
                + (", looping" if args.loop else "")
                + ("" if args.no_clock else ", publishing /clock") + ")",
                flush=True,
            )
            deadline = time.monotonic() + max(0.0, args.delay)
            while time.monotonic() < deadline and not graph.stopped:
                time.sleep(SLICE_S)
            t_wall = time.monotonic()
            period = None if args.no_clock else round(args.clock_period * 1e9)
            count, was_stopped = play(
                events(items, clock_period_ns=period, loop=args.loop), rate=args.rate,
                publish=node.publish_item, publish_clock=node.publish_clock,
                stop=lambda: bool(graph.stopped) or not graph.context.ok(),
            )  # fmt: skip
            print(
                f"{'stopped' if was_stopped else 'done'}: published {count} messages in "
                f"{time.monotonic() - t_wall:.1f} s",
                flush=True,
            )
        finally:
            if graph.context.ok():
                node.flush()
            node.destroy_node()
    return 0
