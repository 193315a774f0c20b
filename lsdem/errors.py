"""Project exceptions.

Every error raised on bad input is a subclass of :class:`LsdemError`, and its message names the
file, field or value at fault. They also derive from the matching built-in exception (ValueError,
OSError) so that generic handlers keep working.
"""


class LsdemError(Exception):
    """Base class of every exception raised by lsdem, imaging, ml and pipelines."""


class ShapeError(LsdemError, ValueError):
    """A level set, mask, mesh or shape is invalid (empty, too small, non-finite, open...)."""


class LibraryFormatError(LsdemError, OSError):
    """A particle-library file is missing, truncated, foreign, or of another schema version."""


class SceneError(LsdemError, ValueError):
    """A scene (particles, materials, walls, loading) is invalid."""


class SimulationError(LsdemError, RuntimeError):
    """A simulation cannot continue (unstable, non-finite state, bad checkpoint)."""


class OutputError(LsdemError, OSError):
    """An output file cannot be written (disk full, file too large, no permission, a folder in
    the way); the message names the file, and an earlier file of that name is left intact."""


class SurrogateError(LsdemError, ValueError):
    """A learned contact-surrogate file is missing, corrupt, of another layout, or made for
    another particle library."""
