"""The package's small exception tree.

Everything the package raises on purpose derives from ``ArcballHidError`` so a
caller can catch it in one place.  Inside the daemon's loops bad input does not
raise at all: it becomes a counted event (see ``framing`` and ``wire``); these
exceptions are for set-up time (a bad config, a device that cannot be opened, a
descriptor with nothing usable in it).
"""


class ArcballHidError(Exception):
    """Base of every error this package raises on purpose."""


class ArcballError(ArcballHidError, ValueError):
    """A bad set-up value (radius, centre, axis, quaternion) or a NaN cursor position."""


class ConfigError(ArcballHidError):
    """A config file or value is wrong.  The message names file, key and what was expected."""

    def __init__(self, message: str, *, path: str | None = None, key: str | None = None) -> None:
        self.path = path
        self.key = key
        where = ": ".join(part for part in (path, key) if part)
        super().__init__(f"{where}: {message}" if where else message)


class SourceError(ArcballHidError):
    """A device spec is malformed, or the device cannot be opened or has gone."""


class OutputError(ArcballHidError):
    """An output URL is malformed, or an output cannot be built."""


class DescriptorError(ArcballHidError):
    """A HID report descriptor is malformed or has no usable pointer fields."""


class FrameError(ArcballHidError):
    """A serial frame is malformed.  The decoder counts these; it raises only in strict helpers."""


class RecordingError(ArcballHidError):
    """An hid-recorder file is malformed (the message names the line)."""
