"""The errors kpid_client raises; all derive from :class:`KpidClientError`.

A rejected contract or a refused mode command is a normal reply, not an exception.
"""

from __future__ import annotations

from collections.abc import Sequence


class KpidClientError(Exception):
    """Root of the errors this library raises."""


class ConnectError(KpidClientError):
    """The Zenoh session could not be opened (no daemon, or nothing listening, at ``endpoints``)."""

    def __init__(self, endpoints: Sequence[str], reason: str):
        self.endpoints = list(endpoints)
        self.reason = reason
        super().__init__(f"cannot connect to {', '.join(self.endpoints) or '(no endpoint)'}: {reason}")


class ConfigFileError(KpidClientError, ValueError):
    """A client Zenoh config file (``zenoh_config=``) is missing or wrong, or names a certificate,
    key or password file that does not exist. Names the file, the key and the reason."""

    def __init__(self, file: str, key: str, reason: str):
        self.file = str(file)
        self.key = key
        self.reason = reason
        super().__init__(f"{self.file}: {key + ': ' if key else ''}{reason}")


class NoReply(KpidClientError, TimeoutError):
    """Nothing arrived on ``key`` within ``timeout_s`` (no daemon for this robot, or it is stuck)."""

    def __init__(self, key: str, endpoints: Sequence[str], timeout_s: float, what: str = "no reply"):
        self.key = key
        self.endpoints = list(endpoints)
        self.timeout_s = timeout_s
        super().__init__(
            f"{what} on {key} within {timeout_s:g} s (connected to {', '.join(self.endpoints) or 'the Zenoh network'}); "
            "is the kpid daemon running for this robot?"
        )


class BadReply(KpidClientError):
    """The daemon answered on ``key`` with an error, or with something that is not the expected JSON."""

    def __init__(self, key: str, reason: str):
        self.key = key
        self.reason = reason
        super().__init__(f"bad reply on {key}: {reason}")


def zenoh_reason(exc: BaseException) -> str:
    """The first line of a Zenoh error without its source location (``  at ...``), or its type name."""
    text = str(exc).strip()
    return (text.splitlines()[0] if text else type(exc).__name__).split("  at ")[0].strip()
