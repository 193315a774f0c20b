"""Exceptions of the imaging package.

Both derive from :class:`lsdem.errors.LsdemError`, so one handler catches every project error,
and from the matching built-in exception, so generic handlers keep working.
"""

from lsdem.errors import LsdemError


class ScanFormatError(LsdemError, OSError):
    """A scan or label file is missing, malformed, truncated or of an unsupported kind.

    The message names the file at fault.
    """


class SegmentationError(LsdemError, ValueError):
    """A volume cannot be segmented (empty, constant, non-finite, no grain or no pore found),
    or a classifier returned unusable probabilities."""
