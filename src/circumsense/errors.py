"""The exceptions circumsense raises for bad input.

Every message names the file (where there is one), the field or byte offset,
the value found and what was expected. A missing or stale *reading* is never an
exception: it is data (``Zone.UNKNOWN``).
"""

from __future__ import annotations


class CircumsenseError(Exception):
    """Base of every error circumsense raises on purpose."""


class ConfigError(CircumsenseError, ValueError):
    """A configuration value is missing, of the wrong type or out of range."""


class CalibrationError(CircumsenseError, ValueError):
    """Calibration points or a calibration file are unusable, or a fit failed."""


class FrameError(CircumsenseError, ValueError):
    """A frame on the wire or in a recording is malformed."""


class DeviceError(CircumsenseError, OSError):
    """A serial port or device cannot be opened or has gone away."""


class RecordingError(CircumsenseError, ValueError):
    """A recording file is unreadable or lacks what was asked of it."""


class ViewerError(CircumsenseError, RuntimeError):
    """The optional live viewer (rerun) is not installed or could not be started."""
