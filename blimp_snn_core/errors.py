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
