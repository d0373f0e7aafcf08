"""Linux kernel PWM and GPIO through sysfs: the motor node's ``pwm`` backend (no ROS here).

Why sysfs: it needs no root daemon (pigpiod) and no extra library; the kernel drivers do
the timing, so the PWM keeps running at its last duty if this process stalls (the motor
node's watchdog and close() zero it). Access is by file permissions: on Raspberry Pi OS
the shipped udev rules give the ``gpio`` group /sys/class/pwm and /sys/class/gpio; elsewhere
add a rule such as (docs/ros.md)::

    SUBSYSTEM=="pwm*", PROGRAM="/bin/sh -c 'chgrp -R gpio /sys%p && chmod -R g=u /sys%p'"

Channels are ``<root>/class/pwm/pwmchip<C>/pwm<N>/{period,duty_cycle,enable}`` (nanoseconds),
exported by writing N to ``pwmchip<C>/export``; the GPIO line is ``<root>/class/gpio/gpio<G>/
{direction,value}``, exported through ``class/gpio/export`` (G is the global line number:
the chip's ``base`` plus the offset, 512 + offset for the Pi's header on 6.x kernels).
``root`` is ``/sys`` on the blimp and a temp folder in the tests.

Every file write is one ``open/write/close``: sysfs attributes take one value per write.
Values are cached and only rewritten when they change (50 Hz x 3 channels would otherwise
be 150 syscalls/s on a Pi Zero); a failed write clears the cache so the next write retries.
"""

from __future__ import annotations

import time
from pathlib import Path

from blimp_snn_core.errors import ConfigError

EXPORT_WAIT_S = 1.0
"""How long to wait for udev to create (and set permissions on) an exported channel."""


def _write(path: Path, value: str | int) -> None:
    with open(path, "w") as f:
        f.write(str(value))


def _wait_exported(folder: Path, files: tuple[str, ...], what: str) -> None:
    """Wait until an exported channel's ``files`` exist and can be written. Why the second
    wait: the kernel creates them root-owned, and udev's rule gives them to the gpio group
    a few ms later; written at once, the first start after each boot failed "Permission
    denied" with a hint to join the group the user was in. A user without the right never
    gets it: after :data:`EXPORT_WAIT_S` the write then says so."""
    import os

    deadline = time.monotonic() + EXPORT_WAIT_S
    paths = [folder / f for f in files]
    while not paths[0].exists():
        if time.monotonic() > deadline:
            raise ConfigError(str(paths[0]), None, f"{what} did not appear after export")
        time.sleep(0.01)
    while not all(os.access(p, os.W_OK) for p in paths) and time.monotonic() < deadline:
        time.sleep(0.01)


class PwmChannel:
    """One sysfs PWM channel with a fixed period; ``duty_ns`` is written only on change."""

    def __init__(self, root: Path, chip: int, channel: int, period_ns: int) -> None:
        self.chip_dir = root / "class" / "pwm" / f"pwmchip{chip}"
        self.dir = self.chip_dir / f"pwm{channel}"
        self.period_ns = int(period_ns)
        self._duty: int | None = None
        if not self.chip_dir.is_dir():
            raise ConfigError(
                str(self.chip_dir), None,
                "no such PWM chip; check the chip number (ls /sys/class/pwm) and the overlay "
                "(e.g. dtoverlay=pwm-2chan)",
            )  # fmt: skip
        try:
            if not self.dir.exists():
                _write(self.chip_dir / "export", channel)
                _wait_exported(self.dir, ("enable", "period", "duty_cycle"), "PWM channel")
            # duty <= period always: zero the duty before changing the period.
            _write(self.dir / "duty_cycle", 0)
            _write(self.dir / "period", self.period_ns)
            _write(self.dir / "duty_cycle", 0)
            _write(self.dir / "enable", 1)
        except OSError as exc:
            raise ConfigError(
                str(self.dir), None,
                f"cannot set up PWM ({exc.strerror}); give this user write access "
                "(group gpio, see docs/ros.md)",
            ) from exc  # fmt: skip
        self._duty = 0

    def set_duty_ns(self, duty_ns: int) -> None:
        duty = min(max(int(duty_ns), 0), self.period_ns)
        if duty == self._duty:
            return
        self._duty = None
        _write(self.dir / "duty_cycle", duty)
        self._duty = duty

    def set_fraction(self, fraction: float) -> None:
        self.set_duty_ns(round(self.period_ns * min(max(fraction, 0.0), 1.0)))

    def disable(self) -> None:
        _write(self.dir / "duty_cycle", 0)
        _write(self.dir / "enable", 0)
        self._duty = None


class GpioLine:
    """One sysfs GPIO output line, exported and driven low at start."""

    def __init__(self, root: Path, line: int) -> None:
        base = root / "class" / "gpio"
        self.dir = base / f"gpio{line}"
        self._value: int | None = None
        try:
            if not self.dir.exists():
                _write(base / "export", line)
                _wait_exported(self.dir, ("value", "direction"), "GPIO line")
            _write(self.dir / "direction", "low")  # output, starting low: no glitch
        except OSError as exc:
            raise ConfigError(
                str(self.dir), None,
                f"cannot set up GPIO ({exc.strerror}); check the line number and write access",
            ) from exc  # fmt: skip
        self._value = 0

    def set(self, high: bool) -> None:
        v = 1 if high else 0
        if v == self._value:
            return
        self._value = None
        _write(self.dir / "value", v)
        self._value = v


class PwmBackend:
    """Two motor PWM channels, the servo PWM channel and the thrust-direction GPIO line.

    ``write(target_deg, angle_deg, motor_v)``: the servo gets the pulse of its *target*
    end (the servo moves itself; the angle estimate is the sequencer's business), the
    direction line is high for downward thrust, and both motors get duty = motor_v / u_max.
    """

    def __init__(
        self,
        root: str | Path,
        *,
        motor_chip: int,
        motor_channels: tuple[int, int],
        motor_frequency_hz: float,
        servo_chip: int,
        servo_channel: int,
        servo_up_us: float,
        servo_down_us: float,
        direction_gpio: int,
        u_max_v: float,
    ) -> None:
        root = Path(root)
        period = round(1e9 / motor_frequency_hz)
        self.motors = [PwmChannel(root, motor_chip, ch, period) for ch in motor_channels]
        self.servo = PwmChannel(root, servo_chip, servo_channel, 20_000_000)  # 50 Hz servo frame
        self.direction = GpioLine(root, direction_gpio) if direction_gpio >= 0 else None
        self.servo_up_ns, self.servo_down_ns = servo_up_us * 1e3, servo_down_us * 1e3
        self.u_max_v = float(u_max_v)

    def write(self, target_deg: float, angle_deg: float, motor_v: float) -> None:
        down = target_deg >= 90.0
        if self.direction is not None:
            self.direction.set(down)
        self.servo.set_duty_ns(round(self.servo_down_ns if down else self.servo_up_ns))
        for m in self.motors:
            m.set_fraction(motor_v / self.u_max_v)

    def zero(self) -> None:
        """Motors to 0 duty (the servo holds its position); tries every motor, then raises."""
        failed: OSError | None = None
        for m in self.motors:
            try:
                m.set_duty_ns(0)
            except OSError as exc:
                failed = failed or exc
        if failed is not None:
            raise failed

    def close(self) -> None:
        """Motors off and disabled; servo pulse stopped (it goes limp, unloaded)."""
        failed: OSError | None = None
        for ch in (*self.motors, self.servo):
            try:
                ch.disable()
            except OSError as exc:
                failed = failed or exc
        if failed is not None:
            raise failed
