"""One error hierarchy for the project: every user-facing error names its input and a fix."""

from __future__ import annotations


class BlimpSnnError(Exception):
    """Base class of every error blimp-snn raises on purpose."""


class ConfigError(BlimpSnnError):
    """A parameter or configuration value is missing, malformed or out of range.

    ``source`` names the file (or other input) and ``field`` the offending entry, so
    the message tells the user exactly what to fix.
    """

    def __init__(self, source: str, field: str | None, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {problem}")


class ControllerFileError(ConfigError):
    """A trained-controller file cannot be loaded (missing, malformed, bad shape or bounds)."""


class NoShippedNetError(ControllerFileError):
    """A mode needs a shipped controller file (``params/snn_*.json``) and none is installed.

    Its own class so that a caller that can fly without it (``blimp-snn sim`` falls back to
    the PID) tells this case from a broken file by type, not by the message's words.
    """


class RecordError(BlimpSnnError):
    """A recording (MCAP) cannot be read, written or replayed; the message names the file.

    The base of :class:`~blimp_snn_core.records.bag.BagError`,
    :class:`~blimp_snn_core.records.flights.FlightError` and
    :class:`~blimp_snn_core.records.replay.ReplayError`, so a caller that waits for a
    growing file catches one class and nobody re-wraps one error's text in another.
    """
