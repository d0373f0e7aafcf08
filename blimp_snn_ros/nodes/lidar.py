"""The ``lidar`` node: TFmini S over a serial port -> ``sensor_msgs/Range`` on ``range``.

A background thread owns the port (open, configure, read, reconnect) and feeds the bytes to
:class:`~blimp_snn_core.drivers.tfmini.TFminiParser`; readings are stamped when their read returns
and handed to the executor through a guard condition, so publishing, parameters and
diagnostics all stay on the executor and parameter services answer while the port blocks.
If the executor falls more than 200 readings (2 s at 100 Hz) behind, the oldest are dropped:
a late range is worthless to a controller.

Invalid readings follow REP-117 and are published (unless ``publish_invalid`` is false):
too close -> ``-inf``, no return or too far -> ``+inf``, saturation or error code -> ``NaN``.
Publishing them tells a subscriber at once that the sensor sees nothing usable (a dropout is
visible in a recording, and a controller need not wait for a staleness timeout); none of those
values lies inside ``[min_range, max_range]``, which is the check every consumer must make.

The port may vanish (USB unplug): the node logs once, reports ERROR naming the port, retries
every ``reconnect_period_s`` and resumes. ``frame_rate_hz`` is re-sent on every connect (a
replugged sensor forgets unsaved settings); ``save_settings`` sends a save only when the rate
is first applied or changed at run time, never on a replug, to spare the sensor's flash.
"""

from __future__ import annotations

import threading
import time
from collections import deque

import serial
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from sensor_msgs.msg import Range

from blimp_snn_core.drivers import tfmini
from blimp_snn_core.errors import ConfigError
from blimp_snn_ros.common import (
    ERROR,
    LIDAR_FRAME,
    OK,
    RANGE_TOPIC,
    SENSOR_QOS,
    WARN,
    Diagnostics,
    add_parameter_callbacks,
    declare,
    run,
)

READ_TIMEOUT_S = 0.05
"""How long a read may block: bounds the thread's reaction to close()."""
NO_FRAMES_WARN_S = 1.0
INVALID_WARN_FRACTION = 0.2
DEFAULT_VARIANCE = 0.06**2
"""Datasheet accuracy +-6 cm (0.1-6 m; +-1 % beyond) taken as one standard deviation."""


class LidarNode(Node):
    """Wires a serial port and a :class:`TFminiParser` to a Range publisher and diagnostics."""

    def __init__(self, **kwargs) -> None:
        super().__init__("lidar", **kwargs)
        try:
            self.port: str = declare(self, "port", "/dev/serial0", "Serial device.", read_only=True)
            self.baud: int = declare(
                self,
                "baud",
                115200,
                "UART baud rate (sensor default 115200).",
                low=9600,
                high=921600,
                read_only=True,
            )
            self.frame_rate_hz: int = declare(
                self,
                "frame_rate_hz",
                0,
                "Sensor frame rate, Hz, sent on every connect; 0 leaves the sensor's own "
                "setting (100 Hz from the factory). Rates of 1000/n Hz are exact.",
                low=0,
                high=tfmini.MAX_FRAME_RATE_HZ,
            )
            self.save_settings: bool = declare(
                self,
                "save_settings",
                False,
                "Save the sensor's settings to its flash at start-up and after a run-time "
                "frame-rate change (never on a reconnect).",
                read_only=True,
            )
            self.frame_id: str = declare(self, "frame_id", LIDAR_FRAME, "Range header frame.")
            self.variance: float = declare(
                self, "variance", DEFAULT_VARIANCE, "Range variance, m^2.", low=0.0, high=1.0
            )
            self.publish_invalid: bool = declare(
                self,
                "publish_invalid",
                True,
                "Publish invalid readings as REP-117 -inf/+inf/NaN ranges; false publishes "
                "valid readings only.",
            )
            self.reconnect_period_s: float = declare(
                self,
                "reconnect_period_s",
                1.0,
                "Wait between attempts to reopen the port, s.",
                low=0.05,
                high=60.0,
            )
        except ParameterException as exc:
            raise ConfigError("lidar parameters", None, str(exc)) from exc
        if not self.frame_id.strip():
            raise ConfigError("lidar parameters", "frame_id", "must not be empty")
        add_parameter_callbacks(self, self._validate, self._apply)

        self.parser = tfmini.TFminiParser()
        self.pub = self.create_publisher(Range, RANGE_TOPIC, SENSOR_QOS)
        self._inbox: deque[tuple[Time, tfmini.Reading | tfmini.Response]] = deque(maxlen=200)
        self._wake = self.create_guard_condition(self._drain)
        self._commands: deque[bytes] = deque()
        self._serial: serial.Serial | None = None
        self.connected = False
        self._configured_once = False
        self._outage_logged = False
        self._error = f"{self.port} not opened yet"
        self._last_frame = time.monotonic()
        self._diag_mark = (time.monotonic(), 0, 0)
        self.diagnostics = Diagnostics(self, self._status, hardware_id=f"tfmini_s {self.port}")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read_loop, name="lidar-serial", daemon=True)
        self._thread.start()

    # --- parameters (executor) ---------------------------------------------------------
    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == "frame_id" and not str(p.value).strip():
                return SetParametersResult(successful=False, reason="frame_id must not be empty")
        return SetParametersResult(successful=True)

    def _apply(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name in ("frame_id", "variance", "publish_invalid", "reconnect_period_s"):
                setattr(self, p.name, p.value)
            elif p.name == "frame_rate_hz":
                self.frame_rate_hz = p.value
                if p.value:
                    self._queue_frame_rate(save=self.save_settings)

    def _queue_frame_rate(self, *, save: bool) -> None:
        hz = self.frame_rate_hz
        if not tfmini.frame_rate_is_exact(hz):
            self.get_logger().warn(f"frame_rate_hz {hz} is not 1000/n: the sensor rounds it")
        self._commands.append(tfmini.set_frame_rate(hz))
        if save:
            self._commands.append(tfmini.save_settings())

    # --- serial thread -----------------------------------------------------------------
    def _read_loop(self) -> None:
        """Open, read and reopen the port until close(); never lets an error end the thread."""
        while not self._stop.is_set():
            try:
                if self._serial is None and not self._open():
                    self._stop.wait(self.reconnect_period_s)
                    continue
                self._read_once()
            except (serial.SerialException, OSError) as exc:
                self._lost(exc)
            except Exception as exc:  # last resort: keep the driver alive, say why
                self.get_logger().error(f"lidar read thread: {exc!r}", throttle_duration_sec=5.0)
                self._stop.wait(READ_TIMEOUT_S)

    def _open(self) -> bool:
        try:
            port = serial.Serial(
                self.port, self.baud, timeout=READ_TIMEOUT_S, write_timeout=1.0, exclusive=True
            )
        except (serial.SerialException, OSError) as exc:
            self._disconnected(f"cannot open {self.port}: {exc}")
            return False
        self.parser.reset()
        if self.frame_rate_hz:
            self._queue_frame_rate(save=self.save_settings and not self._configured_once)
        elif self.save_settings and not self._configured_once:
            self._commands.append(tfmini.save_settings())
        self._configured_once = True
        self._serial, self.connected, self._outage_logged = port, True, False
        self._last_frame = time.monotonic()
        self.get_logger().info(f"{self.port} open at {self.baud} baud")
        return True

    def _read_once(self) -> None:
        port = self._serial
        assert port is not None
        while self._commands:
            port.write(self._commands.popleft())
        data = port.read(max(1, port.in_waiting))
        if not data:
            return
        stamp = self.get_clock().now()
        items = self.parser.feed(data)
        if items:
            self._inbox.extend((stamp, item) for item in items)
            self._wake.trigger()

    def _lost(self, exc: BaseException) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except (serial.SerialException, OSError):
                pass  # the device is already gone
            self._serial = None
        self._disconnected(f"lost {self.port}: {exc}")

    def _disconnected(self, reason: str) -> None:
        """Record the outage; log it once, not at every retry."""
        if not self._outage_logged:
            self.get_logger().error(f"{reason}; retrying every {self.reconnect_period_s} s")
            self._outage_logged = True
        self.connected, self._error = False, reason

    # --- executor ------------------------------------------------------------------------
    def _drain(self) -> None:
        while self._inbox:
            stamp, item = self._inbox.popleft()
            if isinstance(item, tfmini.Response):
                self._log_response(item)
                continue
            self._last_frame = time.monotonic()
            if not item.valid and not self.publish_invalid:
                continue
            msg = Range(
                radiation_type=Range.INFRARED,
                field_of_view=tfmini.FIELD_OF_VIEW_RAD,
                min_range=tfmini.MIN_RANGE_M,
                max_range=tfmini.MAX_RANGE_M,
                range=item.range_m,
                variance=self.variance,
            )
            msg.header.stamp = stamp.to_msg()
            msg.header.frame_id = self.frame_id
            try:
                self.pub.publish(msg)
            except RuntimeError:  # rclpy's RCLError: a signal shut the context down meanwhile
                if self.context.ok():
                    raise
                return

    def _log_response(self, r: tfmini.Response) -> None:
        if r.ok is False:
            self.get_logger().error(f"sensor refused {r.command.name}")
        else:
            self.get_logger().info(f"sensor acknowledged {r.command.name} {r.payload.hex(' ')}")

    def _status(self) -> tuple[int, str, dict[str, object]]:
        now, p = time.monotonic(), self.parser
        t0, frames0, invalid0 = self._diag_mark
        self._diag_mark = (now, p.frames, p.invalid)
        new = p.frames - frames0
        rate = new / max(now - t0, 1e-3)
        invalid_fraction = (p.invalid - invalid0) / new if new else 0.0
        silent = now - self._last_frame
        values = {
            "port": self.port,
            "connected": "yes" if self.connected else "no",
            "frames_per_s": f"{rate:.1f}",
            "frames": p.frames,
            "checksum_errors": p.checksum_errors,
            "invalid_readings": p.invalid,
            "invalid_fraction": f"{invalid_fraction:.2f}",
            "bytes_discarded": p.bytes_discarded,
            "last_invalid": p.last_invalid.text if p.last_invalid else "",
        }
        if not self.connected:
            return ERROR, self._error, values
        warnings = []
        if invalid_fraction > INVALID_WARN_FRACTION:
            why = p.last_invalid.text if p.last_invalid else "?"
            warnings.append(f"{invalid_fraction:.0%} invalid readings (last: {why})")
        if silent > NO_FRAMES_WARN_S:
            warnings.append(f"no frames from {self.port} for {silent:.1f} s")
        if warnings:
            return WARN, "; ".join(warnings), values
        return OK, f"{rate:.0f} frames/s", values

    def close(self) -> None:
        """Stop the read thread and close the port; safe to call twice."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        if self._serial is not None:
            try:
                self._serial.close()
            except (serial.SerialException, OSError):
                pass
            self._serial = None
        self.connected = False


def main(args: list[str] | None = None) -> int:
    """Console entry point ``lidar``."""
    return run(LidarNode, args)
