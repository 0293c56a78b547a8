"""Errors of kpid's MCAP logging. All are :class:`kpid.errors.KpidError` subclasses."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from kpid.errors import KpidError


class LogError(KpidError):
    """Root of the logging errors."""


class LogOpenError(LogError):
    """A log file or directory cannot be opened for writing (missing, not a directory, unwritable).

    ``path`` is the path that failed, ``reason`` says why.
    """

    def __init__(self, path: Any, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"cannot open log {self.path}: {reason}")


class LogOptionError(LogError):
    """A writer option has a value kpid does not accept; carries ``value`` and the valid ``choices``."""

    def __init__(self, option: str, value: Any, reason: str, choices: Iterable[str] | None = None):
        self.option = option
        self.value = value
        self.reason = reason
        self.choices = tuple(choices) if choices is not None else None
        msg = f"{option}={value!r}: {reason}"
        if self.choices:
            msg += f" (choices: {', '.join(self.choices)})"
        super().__init__(msg)


class LogWriteError(LogError):
    """Writing the log failed on the file system (disk full, file removed...).

    Raised by ``close()`` (never by ``write()``), naming the file and the underlying error.
    """

    def __init__(self, path: Any, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"writing log {self.path} failed: {reason}")


class LogReadError(LogError):
    """A file cannot be read as an MCAP log at all (missing, not MCAP, unsupported compression).

    A file that is MCAP but cut off or corrupt is *not* an error: the reader returns what it
    recovered and says so.
    """

    def __init__(self, path: Any, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"cannot read log {self.path}: {reason}")


class ChannelError(LogError):
    """A channel registration is wrong (bad topic, bad schema, topic already registered)."""

    def __init__(self, topic: Any, reason: str):
        self.topic = topic
        self.reason = reason
        super().__init__(f"channel {topic!r}: {reason}")
