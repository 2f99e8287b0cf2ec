"""One error tree for the whole platform.

Every error carries a message that fits on one line and says what went wrong, where, and
how to fix it; the CLI prints it as ``error: <message>`` and exits non-zero.
"""

from __future__ import annotations


class CosimError(Exception):
    """Base of every error ilfas-cosim raises on purpose."""


class ConfigError(CosimError, ValueError):
    """A config, case, preset or map file is wrong (bad value, unknown name, missing file)."""


class BuildError(CosimError):
    """An FMU could not be built from its sources."""


class WriterDied(CosimError):
    """The recording writer process is gone: the episode stops (outcome ``recorder_lost``)
    and the simulator finishes the file itself."""


class ModelError(CosimError):
    """An FMU file is unusable: missing, unreadable, or lacks a required variable."""


class ModelCallError(CosimError):
    """An FMI function of an instance returned an error status.

    Attributes name the instance, the FMI function, the status, the simulated time and the
    FMU's own last log message, which is quoted in the text.
    """

    def __init__(self, instance: str, function: str, status: int, time: float | None,
                 log_message: str | None) -> None:
        self.instance = instance
        self.function = function
        self.status = status
        self.time = time
        self.log_message = log_message
        status_name = {1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}.get(
            status, str(status))
        at = f" at t = {time:g} s" if time is not None else ""
        said = f": {log_message}" if log_message else ""
        super().__init__(f"instance '{instance}': {function} returned fmi2{status_name}{at}{said}")
