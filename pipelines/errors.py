"""Exceptions of the pipelines package.

:class:`PipelineError` derives from :class:`lsdem.errors.LsdemError`, so the command line catches
it with every other project error, and from ``ValueError`` for generic handlers.
"""

from lsdem.errors import LsdemError


class PipelineError(LsdemError, ValueError):
    """A pipeline cannot run: a missing or foreign input file, an unknown scene template, a run
    folder made with other options, or an option out of range. The message names the file,
    option or field at fault."""
