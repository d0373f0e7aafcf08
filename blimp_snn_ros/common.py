"""What every blimp-snn node shares: the contract's rclpy QoS, parameters, diagnostics, main.

The topic contract itself (names, types, QoS, units, endpoints) is one table in
:mod:`blimp_snn_core.records.contract`; this module turns its QoS into rclpy profiles
(:func:`qos`) and keeps the names the nodes use (``RANGE_TOPIC`` ...).
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import os
import re
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterator
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from blimp_snn_core.errors import BlimpSnnError, ConfigError
from blimp_snn_core.inputs import check_regular_file
from blimp_snn_core.records import contract
from blimp_snn_ros import startup, timers
from blimp_snn_ros.domain import domain_id_problem
from blimp_snn_ros.timers import Ticker

RANGE_TOPIC = contract.RANGE
SETPOINT_TOPIC = contract.SETPOINT
COMMAND_TOPIC = contract.COMMAND
ERROR_TOPIC = contract.ERROR
TERM_TOPIC = contract.term_topic("{}")
ACTUATOR_TOPIC = contract.ACTUATOR
LIDAR_FRAME = contract.LIDAR_FRAME
CLOCK_TOPIC = contract.CLOCK
SIM_ALTITUDE_TOPIC = contract.SIM_ALTITUDE
SERVO_JOINT, MOTOR_JOINT = contract.SERVO_JOINT, contract.MOTOR_JOINT

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE,
                "best_effort": ReliabilityPolicy.BEST_EFFORT}  # fmt: skip
_DURABILITY = {"transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
               "volatile": DurabilityPolicy.VOLATILE}  # fmt: skip


def qos(q: contract.Qos | dict[str, Any], *, depth: int | None = None) -> QoSProfile:
    """The rclpy profile of a contract :class:`~blimp_snn_core.records.contract.Qos` (or its
    dict), keep last ``depth`` (default: the contract's)."""
    d = q.as_dict() if isinstance(q, contract.Qos) else q
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=int(depth or d["depth"]),
        reliability=_RELIABILITY.get(str(d["reliability"]), ReliabilityPolicy.RELIABLE),
        durability=_DURABILITY.get(str(d["durability"]), DurabilityPolicy.VOLATILE),
    )  # fmt: skip


SENSOR_QOS = qos(contract.SENSOR)
"""Best effort, keep last 5 (rclpy's sensor-data profile): never wait for a late reading."""
COMMAND_QOS = qos(contract.RELIABLE)
SETPOINT_QOS = qos(contract.LATCHED)
"""Latched: a controller that starts late still gets the current setpoint."""


def message_class(type_name: str) -> type:
    """The installed Python class of ``pkg/msg/Type`` (any spelling), or a BagError.
    (``records.bag`` is imported here, not at the top: it loads mcap, lz4 and zstandard,
    which the controller, lidar and motor never use: 4.6 MB of memory each on the Pi.)"""
    from blimp_snn_core.records import bag

    pkg, ns, name = bag.type_name(type_name).split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    except (ImportError, AttributeError):
        raise bag.BagError(
            f"{type_name}: no Python message class installed; install {pkg} (or leave the "
            "topic out)"
        ) from None


OK, WARN, ERROR, STALE = (
    DiagnosticStatus.OK,
    DiagnosticStatus.WARN,
    DiagnosticStatus.ERROR,
    DiagnosticStatus.STALE,
)


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    low: float | None = None,
    high: float | None = None,
    step: float | None = None,
    read_only: bool = False,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """Declare a parameter with a descriptor (description, range, read-only); return its value.

    ``choices`` is written into the description (ROS has no enum constraint); validate it
    in the node's on-set callback.
    """
    desc = description if not choices else f"{description} One of: {', '.join(choices)}."
    d = ParameterDescriptor(description=desc, read_only=read_only)
    if low is not None and high is not None:
        if isinstance(default, bool):
            raise TypeError("ranges apply to numbers, not booleans")
        if isinstance(default, int):
            d.integer_range = [
                IntegerRange(from_value=int(low), to_value=int(high), step=int(step or 1))
            ]
        else:
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=float(low), to_value=float(high), step=float(step or 0.0)
                )
            ]
    value = node.declare_parameter(name, default, d).value
    if isinstance(default, list) and not value:
        # rcl cannot type an empty list (``-p 'levels:=[]'``, ``levels: []`` in a file):
        # rclpy hands back None, and every list parameter of ours needs an element.
        raise ConfigError(
            f"{node.get_name()} parameters", name,
            "an empty list is not allowed (rcl cannot type it); give at least one element, "
            "or leave the parameter out for its default",
        )  # fmt: skip
    return value


def one_line(exc: BaseException, limit: int = 300) -> str:
    """``Type: message`` of an exception on one line (exit-2 messages are one line)."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}"[:limit]


def file_errors() -> tuple[type[BaseException], ...]:
    """What a loader can raise on file content it did not foresee, besides our own errors.

    Undecodable bytes (UnicodeDecodeError is a ValueError), a value of another type or
    size than expected (TypeError, AttributeError, KeyError, IndexError, OverflowError,
    MemoryError for an absurd length), nesting deeper than the stack, a YAML error or an
    OSError the loader did not wrap. Not NameError, ImportError, AssertionError ...:
    those are bugs whatever the file says, and keep their traceback.
    """
    import yaml

    return (OSError, ValueError, TypeError, AttributeError, LookupError, ArithmeticError,
            MemoryError, RecursionError, yaml.YAMLError)  # fmt: skip


@contextlib.contextmanager
def named_file(param: str, path: str) -> Iterator[None]:
    """Turn an unforeseen error from loading the file that ``param`` names into a ConfigError.

    Why here and not in ``run``: ``run`` turns :class:`BlimpSnnError` into exit 2 with one
    line and lets anything else keep its traceback, so that a bug is never reported as bad
    input. Loading a file the user named is the one place where any of :func:`file_errors`
    says "this file is bad" (the loaders in the core cannot foresee every content), so
    only this scope converts them, naming the parameter and the file. An empty ``path``
    (the shipped file) is not the user's input: its errors pass unchanged.

    A path that is there but is not a regular file (a FIFO, a device, a folder) is refused
    before any loader opens it: read on a node's executor, a FIFO blocked it for good
    (parameter services unanswered, ticks stopped, SIGINT ignored).
    """
    why = check_regular_file(path) if path else None
    if why is not None:
        raise ConfigError(str(path), param, why)
    try:
        yield
    except BlimpSnnError:
        raise
    except Exception as exc:
        if not path or not isinstance(exc, file_errors()):
            raise
        raise ConfigError(str(path), param, f"cannot be loaded ({one_line(exc)})") from exc


def refuse_unexpected(node: Node, params: list[Any], exc: Exception) -> Any:
    """The refusal of a parameter change whose check raised an unforeseen exception.

    Logged with its traceback (a bug stays visible), refused with a reason naming the
    parameters and values, so the caller gets an answer and the node keeps running.
    """
    names = ", ".join(f"{p.name}={p.value!r}" for p in params)
    node.get_logger().error(
        f"parameter change {names} refused: {one_line(exc)}\n{traceback.format_exc()}"
    )
    return refuse(f"{names}: refused ({one_line(exc)}); the previous values stay")


def add_parameter_callbacks(
    node: Node, validate: Callable[[list[Any]], Any], apply: Callable[[list[Any]], None]
) -> None:
    """Register a node's on-set and post-set callbacks behind a last-resort guard.

    Why: rclpy runs them inside the parameter service; an exception there escapes the
    executor, the caller (``ros2 param set``) gets no answer and the node dies. Guarded, an
    exception in ``validate`` refuses the change (:func:`refuse_unexpected`); one in
    ``apply`` (the change is already made) is logged, and the node flies on.
    """

    def on_set(params: list[Any]) -> Any:
        try:
            return validate(params)
        except Exception as exc:
            return refuse_unexpected(node, params, exc)

    def post_set(params: list[Any]) -> None:
        try:
            apply(params)
        except Exception as exc:
            names = ", ".join(p.name for p in params)
            node.get_logger().error(
                f"applying {names} failed: {one_line(exc)}\n{traceback.format_exc()}"
            )

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)


class QosWatch:
    """Publishers a subscription cannot match, for the node's diagnostics.

    Why: DDS delivers nothing from a publisher whose QoS the subscription refuses (a
    volatile or best-effort ``altitude_setpoint`` publisher, rclpy's default, against the
    controller's reliable, transient-local subscription): the controller stayed at "no
    setpoint yet" and only one rclpy log line said why. Each such publisher is now named
    in the node's WARN diagnostic until a message on that topic arrives.
    """

    def __init__(self, node: Node) -> None:
        self.node = node
        self.mismatch: dict[str, str] = {}

    def callbacks(self, topic: str, profile: QoSProfile) -> Any:
        """The ``event_callbacks`` for a subscription to ``topic`` with ``profile``."""
        from rclpy.event_handler import SubscriptionEventCallbacks

        wanted = (f"{profile.reliability.name.lower()}, "
                  f"{profile.durability.name.lower().replace('_', ' ')}")  # fmt: skip

        def incompatible(info: Any) -> None:
            policy = getattr(info.last_policy_kind, "name", str(info.last_policy_kind))
            policy = policy.removeprefix("RMW_QOS_POLICY_").lower()
            text = (f"{topic}: a publisher offers QoS this node cannot take ({policy}), so "
                    f"none of its messages arrive; publish {wanted} (docs/ros.md)")  # fmt: skip
            if topic not in self.mismatch:
                self.node.get_logger().warning(text)
            self.mismatch[topic] = text

        return SubscriptionEventCallbacks(incompatible_qos=incompatible)

    def seen(self, topic: str) -> None:
        """A message on ``topic`` arrived: a matching publisher is there."""
        if self.mismatch:
            self.mismatch.pop(topic, None)

    def warnings(self) -> list[str]:
        return list(self.mismatch.values())


NO_CLOCK_WARN_S = 5.0
"""Wall seconds of simulated time standing still after which a node on it warns (longer
than the paused start of ``blimp-snn sim``, about 5 s on a loaded 2-core machine)."""


class Diagnostics:
    """Publishes one DiagnosticStatus on /diagnostics at ``rate_hz`` from a status callback.

    The callback returns ``(level, message, {key: value})``; it is called on the node's
    executor, so it may read the node's counters without locks.

    ``timer=False``: no timer of its own; the node calls :meth:`maybe_publish` from its
    periodic callback (controller, motor, setpoint): one tick per node and clock update.
    Why first: on simulated time a 1 Hz rcl timer fell due on the same /clock message as
    a 10 or 50 Hz one once a second, and rclpy's EventsExecutor then at times lost the
    control tick (0-7 times in 350 s, always at t = x.2 s). The cause was its repeated
    dispatch of ROS-time timers, which :class:`blimp_snn_ros.timers.Ticker` (this class's
    own timer too) now avoids.

    On simulated time a node whose ticks wait for /clock published nothing at all while
    no /clock came (the controller started without the sim, or the sim gone): a steady
    1 Hz check publishes the status as WARN once simulated time has not moved for
    :data:`NO_CLOCK_WARN_S` of wall time (no /clock, or a paused simulation: a slow one
    still moves, so it is no warning).
    """

    def __init__(
        self,
        node: Node,
        status: Callable[[], tuple[int, str, dict[str, Any]]],
        *,
        rate_hz: float = 1.0,
        hardware_id: str = "",
        timer: bool = True,
    ) -> None:
        self.node, self.status, self.hardware_id = node, status, hardware_id
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.period_ns = round(1e9 / rate_hz)
        self._last_ns: int | None = None
        self._seen_ns: int | None = None
        self._seen_wall = time.monotonic()
        self.timer = Ticker(node, 1.0 / rate_hz, self.publish) if timer else None
        self._stand_check = None if timer else node.create_timer(
            1.0, self._check_clock, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _check_clock(self) -> None:
        """Publish from the steady clock when simulated time stands (see the class doc)."""
        clock = self.node.get_clock()
        now_ns, wall = clock.now().nanoseconds, time.monotonic()
        if now_ns != self._seen_ns or not getattr(clock, "ros_time_is_active", False):
            self._seen_ns, self._seen_wall = now_ns, wall
            return
        age = wall - self._seen_wall
        if age >= NO_CLOCK_WARN_S:
            self.publish(stalled=f"simulated time has stood at {now_ns * 1e-9:.1f} s for "
                         f"{age:.0f} s (no /clock, or the simulation is paused)")  # fmt: skip

    def maybe_publish(self) -> None:
        """Publish if a period of the node's clock has passed since the last one (or the
        clock went back, as when a simulation restarts)."""
        now = self.node.get_clock().now().nanoseconds
        last = self._last_ns
        if last is None or now < last or now - last >= self.period_ns - 1_000:
            self._last_ns = now
            self.publish()

    def publish(self, stalled: str = "") -> None:
        level, message, values = self.status()
        if stalled:
            level, message = max(level, WARN), f"{stalled}; {message}"
        st = DiagnosticStatus(
            level=level,
            name=self.node.get_fully_qualified_name().lstrip("/"),  # (blimp1/controller:
            # /diagnostics is absolute, so two blimps' statuses meet there)
            message=message,
            hardware_id=self.hardware_id,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
        )
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(arr)


class _StopFlag:
    """SIGINT/SIGTERM recorder installed before ``rclpy.init`` (see :func:`run`)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.old: dict[int, Any] = {}

    def install(self) -> None:
        for s in (signal.SIGINT, signal.SIGTERM):
            # From the start-up handler (blimp_snn_ros.startup) to this one in one call, so
            # no signal finds Python's default in between; restore() goes back past both.
            self.old[s] = startup.original(s, signal.signal(s, self._on_signal))
        startup.unblock()  # (a backstop: a conducted node whose start-up handler never armed)

    def restore(self) -> None:
        for s, h in self.old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        self.old.clear()

    def _on_signal(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            # A second signal: the user insists (a hung close, say). Leave by the
            # default route; this is the only place a KeyboardInterrupt can come from.
            raise KeyboardInterrupt
        self.signum = signum

    @property
    def set(self) -> bool:
        return self.signum is not None


SPIN_POLL_S = 0.1
"""How often the spin loop looks at the stop flag: the bound on the reaction to a signal."""

EXECUTOR_ENV = "BLIMP_SNN_EXECUTOR"
"""Environment variable choosing every node's executor: ``events`` (default) or ``single``."""
EXECUTORS = ("events", "single")
DEFAULT_EXECUTOR = "events"
"""rclpy.experimental.EventsExecutor: the same callbacks dispatched from C++ (rmw event
callbacks queue the work) instead of a wait set rebuilt in Python on every wake-up;
measured in docs/benchmarks.md (ROS section): less CPU per tick and a shorter reaction.
``BLIMP_SNN_EXECUTOR=single`` switches every node back to SingleThreadedExecutor."""


def executor_name(env: dict[str, str] | None = None) -> str:
    """The executor the nodes use, from :data:`EXECUTOR_ENV`; ConfigError when unknown."""
    raw = (os.environ if env is None else env).get(EXECUTOR_ENV, "")
    name = raw.strip().lower() or DEFAULT_EXECUTOR
    if name not in EXECUTORS:
        raise ConfigError(EXECUTOR_ENV, None, f"{raw!r} is not one of {', '.join(EXECUTORS)}")
    return name


def make_executor(context: rclpy.Context, name: str | None = None) -> Any:
    """An executor on ``context``: ``events`` or ``single`` (default: :func:`executor_name`).

    Both are driven the same way by :func:`run`: ``spin_once(timeout_sec)`` runs at most one
    user callback or returns after the timeout, with the GIL released while it waits, so
    the Python stop flag is looked at between callbacks and at least every timeout.
    """
    name = name or executor_name()
    if name == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)


def run(
    make_node: Callable[..., Node], args: list[str] | None = None
) -> int:
    """The main of every node: spin until SIGINT/SIGTERM, then close while ROS is still up.

    Why not ``rclpy.init(); rclpy.spin(node)``: rclpy's C signal handler chains to
    Python's, so a KeyboardInterrupt can fire at any bytecode, including inside the
    conversion of a message being taken (pybind11 then raises RuntimeError), while
    rclpy's signal thread has not yet shut the context down; the node then exited 1
    about once in 140 stops under load. And when rclpy does shut the context first, a
    last publish in ``close()`` (the motor's 0 V) cannot go out any more.

    So this main owns the signals: a Python handler that only records the signal is
    installed before ``rclpy.init(signal_handler_options=NO)``, the executor spins in
    slices of :data:`SPIN_POLL_S` and stops between callbacks when the flag is set, and
    only then ``node.close()`` runs (the context is still valid, so its last messages
    are published), the executor is shut down, the node is destroyed and ROS shut down.
    Exit 0 after a signal.

    Why the executor goes before the node: the EventsExecutor holds each entity "in use"
    and lets go of them only in its own teardown (``remove_node`` just schedules it); a
    node destroyed first leaves its entities' destruction to that teardown, inside the
    executor's ``shutdown``, and there the setpoint hung at exit twice in 11 suite runs
    (its stack, 2026-12-16: ``executor.shutdown`` -> an event handler's ``__exit__``).
    Shut down first, the executor only lets go, and ``destroy_node`` then
    destroys entities no executor references.

    Exit 2 with one line on stderr for input the node cannot run with: arguments ROS
    cannot parse (``rclpy.init``), a :class:`BlimpSnnError` while building the node
    (bad mode, controller file, parameter), and a params file or ``-p`` value of the wrong
    type for a declared parameter (:func:`check_param_args`), which rcl would drop silently,
    and an unknown :data:`EXECUTOR_ENV`; also a wrongly typed parameter of rclpy's own
    (``use_sim_time``), which ``Node.__init__`` refuses before any check of ours. A node
    that must refuse before it touches anything (the recorder opens its file, which
    ``overwrite`` truncates) runs the check itself: :func:`started_with` gives it the
    arguments. The executor (:func:`make_executor`) does not change any of this: both kinds honour
    ``signal_handler_options=NO`` (they install no handler of their own) and return from
    ``spin_once`` between callbacks. A node with a
    guard condition (the lidar's serial thread wakes the executor with one) gets the
    SingleThreadedExecutor: the EventsExecutor refuses guard conditions.
    """
    from rclpy.signals import SignalHandlerOptions

    try:
        kind = executor_name()
    except BlimpSnnError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    problem = domain_id_problem(os.environ.get("ROS_DOMAIN_ID", ""))
    if problem:
        print(f"error: ROS_DOMAIN_ID {problem}", file=sys.stderr)
        return 2
    stray = stray_args(sys.argv if args is None else list(args))
    if stray:
        print(f"error: {stray}", file=sys.stderr)
        return 2
    stop = _StopFlag()
    stop.install()
    context = rclpy.Context()
    try:
        rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # RCLError, RCLInvalidROSArgsError, ... (rclpy has no base)
        stop.restore()
        text = rcl_message(exc)
        if "logging" in text:  # (HOME, ROS_HOME or ROS_LOG_DIR, not the arguments: a
            # container run with a --user the image does not know has HOME=/)
            print(f"error: cannot start ROS: {text}; set ROS_LOG_DIR (or HOME) to a "
                  "writable folder", file=sys.stderr)  # fmt: skip
        else:
            print(f"error: ROS arguments ({ros_args_text(args)}): {text}", file=sys.stderr)
        return 2
    node = None
    executor = None
    code = 0
    argv = sys.argv if args is None else list(args)
    try:
        vars(context)[ARGV_ATTR] = argv
        node = make_node(context=context)
        check_param_args(node, argv)
        if kind == "events" and list(node.guards):
            kind = "single"  # the EventsExecutor refuses guard conditions (the lidar's wake-up)
        executor = make_executor(context, kind)
        executor.add_node(node)
        gc.collect()
        gc.freeze()  # setup's objects (nets, params, rclpy entities) leave the collector's scans
        while not stop.set and context.ok():
            executor.spin_once(timeout_sec=SPIN_POLL_S)
    except BlimpSnnError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 2
    except InvalidParameterTypeException as exc:  # rclpy's own (use_sim_time) refused
        if node is not None:
            raise
        print(f"error: {_refused_at_init(exc, argv)}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            if node is not None:
                close = getattr(node, "close", None)
                if callable(close):
                    close()
                timers.cancel_all(node)  # (their jump callbacks live on the node clock)
        finally:
            try:
                if executor is not None:  # first: let go of the node's entities ...
                    if node is not None:
                        executor.remove_node(node)
                    executor.shutdown(timeout_sec=1.0)
                if node is not None:  # ... then destroy them (see the docstring)
                    node.destroy_node()
            finally:
                rclpy.try_shutdown(context=context)
                stop.restore()
    return code


def stray_args(argv: list[str]) -> str:
    """Why ``argv`` cannot run a node of ours ("" when it can): an argument outside the
    ``--ros-args`` sections.

    Why refuse: our nodes take no arguments of their own, and rcl reads nothing outside
    those sections except the ROS 1 remap syntax. ``controller -p mode:=pd`` (the
    ``--ros-args`` forgotten) became a deprecated remap rule ``mode:=pd`` and a stray
    ``-p``, and the node flew its default mode, ``pid``, with one rcl warning about remap
    syntax. On a blimp that is the wrong controller without a word, so the node says
    what it got and how to write it, and exits 2 before anything starts. A remap in the
    old syntax (``range:=/lidar/range``) is refused the same way: rcl marks it
    deprecated, and ``--ros-args -r`` says the same thing.
    """
    stray, in_ros = [], False
    for a in argv[1:]:
        if a == "--ros-args":
            in_ros = True
        elif a == "--" and in_ros:
            in_ros = False
        elif not in_ros:
            stray.append(a)
    if not stray:
        return ""
    name = os.path.basename(argv[0]) if argv else "node"
    hint = []
    for i, a in enumerate(stray):
        if ":=" in a and not a.startswith("-"):
            after = stray[i - 1] if i else ""
            flag = after if after in ("-p", "--param", "-r", "--remap") else None
            if flag in ("-r", "--remap"):
                hint.append(f"{name} --ros-args -r {a}")
            elif flag:
                hint.append(f"{name} --ros-args -p {a}")
            else:
                hint.append(f"{name} --ros-args -p {a} (a parameter) or -r {a} (a remap)")
    words = " ".join(repr(a) if not a or " " in a else a for a in stray)
    text = f"{name} takes no arguments outside --ros-args; got: {words}"
    if hint:
        text += ". ROS arguments go after --ros-args, e.g. " + "; ".join(dict.fromkeys(hint))
    return text


_VALUE_FLAGS = frozenset(
    "-r --remap -e --enclave --log-level --log-config-file --log-file-name".split()
)
"""ROS arguments (other than parameters) that take a value: skipped when reading params."""


def param_sources(argv: list[str]) -> list[tuple[str, dict[str, dict[str, Any]]]]:
    """Every ``--params-file`` and ``-p`` of the ROS arguments, in order.

    Each is ``(source, {node key: {parameter: value}})``: the file's node sections (nested
    namespaces joined with ``/``, nested parameter maps with ``.``), or ``/**`` for ``-p``.
    The files have already passed rcl's parser (``rclpy.init``), so they are valid YAML;
    values are typed as rcl types them (:mod:`blimp_snn_ros.rcl_yaml`: ``1e-1`` is a
    double), and a file is read as libyaml reads it (UTF-8, or UTF-16 with its mark).
    """

    from blimp_snn_ros import rcl_yaml

    out: list[tuple[str, dict[str, dict[str, Any]]]] = []
    in_ros, i = False, 0
    while i < len(argv):
        a = argv[i]
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a == "--params-file" and i + 1 < len(argv):
            i += 1
            path = argv[i]
            try:
                with open(path, "rb") as f:
                    docs = rcl_yaml.load_all(f.read())
            except file_errors():
                docs = []  # rcl read it; if we cannot, there is nothing to compare
            if len(docs) > 1:  # (rcl reads them all, in order: each checked as a source)
                out.extend((f"{path} (document {k})", _node_sections(doc))
                           for k, doc in enumerate(docs, 1))  # fmt: skip
            else:
                out.append((path, _node_sections(docs[0] if docs else None)))
        elif in_ros and a in ("-p", "--param") and i + 1 < len(argv):
            i += 1
            name, sep, text = argv[i].partition(":=")
            key = "/**"
            if ":" in name:  # (rcl's -p node_name:param_name:=value: for that node only)
                key, _, name = name.partition(":")
            if sep:
                try:
                    value = rcl_yaml.load(text)
                except file_errors():
                    value = text
                out.append((f"-p {argv[i]}", {key: {name: value}}))
        elif in_ros and a in _VALUE_FLAGS:
            i += 1
        i += 1
    return out


def _node_sections(doc: Any, prefix: str = "") -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    if not isinstance(doc, dict):
        return out
    for key, val in doc.items():
        if not isinstance(val, dict):
            continue
        name = f"{prefix}/{key}" if prefix else str(key)
        if "ros__parameters" in val:
            out.setdefault(name, {}).update(_flatten(val["ros__parameters"]))
        out.update(_node_sections({k: v for k, v in val.items() if k != "ros__parameters"},
                                  name))  # fmt: skip
    return out


def _flatten(params: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(params, dict):
        return {}
    out: dict[str, Any] = {}
    for k, v in params.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, name + "."))
        else:
            out[name] = v
    return out


def _matches(key: str, fqn: str) -> bool:
    """rcl's node-name match, leading slash optional: ``**`` is any number of names, none
    included (``/**/controller`` is ``/controller`` too: it had been read as needing one
    namespace, so a wrongly typed value there went unchecked and a false warning said the
    section did not apply), ``*`` one name or part of one."""
    tokens = key.strip("/").split("/")
    parts = []
    for k, tok in enumerate(tokens):
        last = k == len(tokens) - 1
        if tok == "**":
            parts.append(".*" if last else "(?:[^/]+/)*")
        else:
            parts.append(re.escape(tok).replace(r"\*", "[^/]*") + ("" if last else "/"))
    return re.fullmatch("".join(parts), fqn.strip("/")) is not None


_T = ParameterType
_TYPE_WORDS = {
    _T.PARAMETER_BOOL: "a bool", _T.PARAMETER_INTEGER: "an integer",
    _T.PARAMETER_DOUBLE: "a double", _T.PARAMETER_STRING: "a string",
    _T.PARAMETER_BYTE_ARRAY: "a byte array", _T.PARAMETER_BOOL_ARRAY: "a bool list",
    _T.PARAMETER_INTEGER_ARRAY: "an integer list", _T.PARAMETER_DOUBLE_ARRAY: "a double list",
    _T.PARAMETER_STRING_ARRAY: "a string list",
}  # fmt: skip
_LISTS = {
    _T.PARAMETER_BOOL: _T.PARAMETER_BOOL_ARRAY, _T.PARAMETER_INTEGER: _T.PARAMETER_INTEGER_ARRAY,
    _T.PARAMETER_DOUBLE: _T.PARAMETER_DOUBLE_ARRAY, _T.PARAMETER_STRING: _T.PARAMETER_STRING_ARRAY,
}  # fmt: skip
"""Element type -> list type."""


def _value_type(v: Any) -> int | None:
    """The ParameterType rcl gives a YAML value (None: an empty list, fits any list)."""
    if isinstance(v, bool):
        return _T.PARAMETER_BOOL
    if isinstance(v, int):
        return _T.PARAMETER_INTEGER
    if isinstance(v, float):
        return _T.PARAMETER_DOUBLE
    if isinstance(v, list):
        if not v:
            return None
        kinds = {_value_type(x) for x in v}
        return _LISTS.get(kinds.pop(), _T.PARAMETER_NOT_SET) if len(kinds) == 1 else 0
    return _T.PARAMETER_STRING


def check_param_args(node: Node, argv: list[str]) -> list[tuple[str, str]]:
    """Refuse a params file or ``-p`` value whose type differs from the declared one.

    rcl layers ``--params-file`` files and ``-p`` values per key, and rclpy refuses a
    value of another type only when it is the one that wins; a wrongly typed value that
    is shadowed (a node section over ``-p``, a later file over an earlier) is dropped
    without a word, and the node runs with a value the user did not mean. So every value
    aimed at this node (its name or a wildcard) is compared with the declared type.
    Raises :class:`ConfigError` naming the file, the node and the parameter.

    A parameter the node does not declare, given by ``-p`` or in the node's own section
    (not a wildcard one, which other nodes share), is ignored by rclpy without a word: a
    typo (``stale_timeout``) left the default in force. Each is logged as a warning, once
    per node, and returned as ``(source, name)``; ROS's convention (ignore) is kept.
    """
    fqn = node.get_fully_qualified_name()
    unknown: list[tuple[str, str]] = []
    for source, sections in param_sources(argv):
        for key, params in sections.items():
            if not _matches(key, fqn):
                continue
            for name, value in params.items():
                if not node.has_parameter(name):
                    if source.startswith("-p ") or "*" not in key:
                        unknown.append((source, name))
                    continue
                desc = node.describe_parameter(name)
                want = desc.type or node.get_parameter(name).type_.value
                if desc.dynamic_typing or not want:
                    continue
                got = _value_type(value)
                if got == want or (got is None and want in _LISTS.values()):
                    continue
                hint = ""
                if want == _T.PARAMETER_DOUBLE and got == _T.PARAMETER_INTEGER:
                    hint = f" (write {float(value)!r})"
                elif want == _T.PARAMETER_DOUBLE_ARRAY and got == _T.PARAMETER_INTEGER_ARRAY:
                    hint = f" (write {[float(x) for x in value]!r})"
                raise ConfigError(
                    source, f"{key} {name}",
                    f"{value!r} is {_TYPE_WORDS.get(got, 'a mixed list')}, but node "
                    f"{fqn} declares {name} as {_TYPE_WORDS.get(want, 'another type')}"
                    f"{hint}; rcl would drop it silently",
                )  # fmt: skip
    warned = vars(node).setdefault("_blimp_snn_unknown_warned", set())
    for source, name in unknown:
        if (source, name) not in warned:
            warned.add((source, name))
            node.get_logger().warning(f"{source}: {name} is not a parameter of {fqn}; "
                                      "ignored (a typo?)")  # fmt: skip
    for source, key in missed_sections(node, argv):
        if (source, key) not in warned:
            warned.add((source, key))
            node.get_logger().warning(
                f"{source}: its section {key!r} does not match this node, {fqn} (a namespace "
                f"or a renamed node?), so none of its values apply; name the section {fqn} "
                f"or /**/{node.get_name()}")  # fmt: skip
    return unknown


def missed_sections(node: Node, argv: list[str]) -> list[tuple[str, str]]:
    """The params files' sections meant for this node that rcl will not apply to it.

    Why: rcl matches a section by the node's full name, so ``params/motor.yaml``'s
    ``motor:`` stops applying once the node runs under a namespace (``-r __ns:=/blimp``):
    the motor then drove the default GPIO line, without a word. ROS's rule is kept (the
    values are not applied), but the sections named after this node (their last name
    part) of a file where none of those match it are reported as ``(file, section)``; a
    wildcard section (``/**``) beside them does not make them apply.
    """
    fqn, name = node.get_fully_qualified_name(), node.get_name()
    out: list[tuple[str, str]] = []
    for source, sections in param_sources(argv):
        mine = [k for k in sections if k.strip("/").rsplit("/", 1)[-1] == name]
        if not source.startswith("-p ") and mine and not any(_matches(k, fqn) for k in mine):
            out += [(source, k) for k in mine]
    return out


ARGV_ATTR = "_blimp_snn_argv"
"""Where :func:`run` keeps the command line on the node's context (:func:`started_with`)."""


def started_with(context: Any) -> list[str] | None:
    """The command line :func:`run` started the node on ``context`` with (None outside it),
    for a node that runs :func:`check_param_args` before it opens anything."""
    return vars(context).get(ARGV_ATTR)


_REFUSED = re.compile(r"Trying to set parameter '(?P<name>[^']+)' to '(?P<value>.*)' of type "
                      r"'\w+', expecting type '(?P<want>\w+)'")  # fmt: skip


def _refused_at_init(exc: InvalidParameterTypeException, argv: list[str]) -> str:
    """One line for a parameter rclpy's ``Node.__init__`` itself refused: a wrongly typed
    ``use_sim_time`` (the TimeSource declares it) raises there, before any of ours is
    declared or :func:`check_param_args` can run.

    Names the source of the refused value: among the files and ``-p`` values that set the
    parameter, those whose value has another type than the one expected and reads as the
    refused one (a source setting it correctly, or only for another node, is not it; which
    of several wins is rcl's section order, so all that fit are named).
    """
    text = str(exc).rsplit(": ", 1)[0]
    m = _REFUSED.search(text)
    if m is None:
        return f"ROS arguments ({ros_args_text(argv)}): {text}"
    name, value = m["name"], m["value"]
    want = getattr(_T, f"PARAMETER_{m['want']}", None)
    fits = []
    for src, sections in param_sources(argv):
        for params in sections.values():
            if name in params and _value_type(params[name]) != want \
                    and str(params[name]) == value and src not in fits:  # fmt: skip
                fits.append(src)
    where = " or ".join(fits) if fits else f"ROS arguments ({ros_args_text(argv)})"
    return f"{where}: {name}: {text}"


def ros_args_text(args: list[str] | None) -> str:
    argv = sys.argv[1:] if args is None else list(args)[1:]
    return " ".join(argv) or "(none)"


def rcl_message(exc: BaseException) -> str:
    """rcl's error as one line, without its source locations (``, at /path/file.c:352``)."""
    text = " ".join(str(exc).split())
    text = re.sub(r",? at \S+\.c:\d+", "", text).replace("failed to initialize rcl: ", "")
    return text.replace("Error: error not set", "").strip(" .")[:300] or type(exc).__name__


def now_s(node: Node) -> float:
    """The node clock (ROS time: simulated when use_sim_time is on) in seconds."""
    return node.get_clock().now().nanoseconds * 1e-9


def elapsed_s(node: Node) -> float:
    """The node's time for ages and intervals, s: simulated time with ``use_sim_time``, else
    the steady clock. Why not ROS time on wall time: that is the system clock, which NTP
    steps (by days on a Pi without a real-time clock, when it first syncs): a reading then
    looked hours old or from the future, the controller was reset, and the watchdog tripped.
    Stamps in messages stay ROS time (:func:`now_s`)."""
    if getattr(node.get_clock(), "ros_time_is_active", False):
        return now_s(node)
    return time.monotonic()


def refuse(reason: str) -> Any:
    """A failed SetParametersResult with ``reason`` (import-light helper for on-set callbacks)."""
    from rcl_interfaces.msg import SetParametersResult

    return SetParametersResult(successful=False, reason=reason)


def accept() -> Any:
    from rcl_interfaces.msg import SetParametersResult

    return SetParametersResult(successful=True)
