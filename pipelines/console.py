"""Messages and progress bars of the pipelines, at three levels: quiet, normal, verbose.

Every long stage shows a rich progress bar (on standard error, so that standard output stays
clean for what the user asked for) unless the reporter is quiet. :func:`command_terminal` is
what the ``lsdem`` command does with Python warnings and log records while a command runs; it
is installed by the command only, never on import.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import warnings

from rich.console import Console
from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn


class Reporter:
    """Where a pipeline says what it does.

    Parameters
    ----------
    quiet : bool
        Only errors (and the final result line of a command).
    verbose : bool
        Also the details of every choice and stage.
    file : file-like, optional
        Destination of messages (default standard error).
    """

    def __init__(self, quiet: bool = False, verbose: bool = False, file=None):
        self.quiet = bool(quiet)
        self.verbose = bool(verbose) and not self.quiet
        self.console = Console(file=file or sys.stderr, highlight=False, soft_wrap=True)

    def info(self, message: str) -> None:
        """A line shown unless quiet."""
        if not self.quiet:
            self.console.print(message, markup=False)

    def detail(self, message: str) -> None:
        """A line shown only when verbose."""
        if self.verbose:
            self.console.print(message, markup=False)

    def choice(self, what: str, value, why: str) -> None:
        """Report a choice the pipeline made for the user, and why."""
        self.info(f"  {what}: {value}  ({why})")

    @contextlib.contextmanager
    def progress(self, description: str, total: float | None = None):
        """A progress bar; yields ``advance(amount)``, or ``update(completed=...)`` via ``.update``.

        Parameters
        ----------
        description : str
        total : float, optional
            None for an indeterminate spinner.
        """
        if self.quiet:
            yield _Silent()
            return
        columns = [
            SpinnerColumn(),
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TimeElapsedColumn(),
        ]
        with Progress(*columns, console=self.console, transient=True) as bar:
            task = bar.add_task(description, total=total)
            yield _Bar(bar, task)


class _Bar:
    def __init__(self, bar, task):
        self.bar, self.task = bar, task

    def advance(self, amount: float = 1.0) -> None:
        self.bar.advance(self.task, amount)

    def update(self, completed: float | None = None, description: str | None = None) -> None:
        kw = {}
        if completed is not None:
            kw["completed"] = completed
        if description is not None:
            kw["description"] = description
        self.bar.update(self.task, **kw)


class _Silent:
    def advance(self, amount: float = 1.0) -> None:
        pass

    def update(self, completed: float | None = None, description: str | None = None) -> None:
        pass


#: Loggers of the project's packages (``logging.getLogger(__name__)`` in any of their modules).
PROJECT_LOGGERS = ("lsdem", "imaging", "ml", "pipelines")


class WarningTally:
    """Python warnings gathered while a command runs, one entry per place that raised them.

    Warnings from one ``warnings.warn`` call (one category, file and line) form one entry, so
    that a check made per grain (``shape label 7: ... the grid is too coarse``) reads as one
    line with a count rather than one line per grain.
    """

    def __init__(self):
        self._entries = {}  # (category, filename, lineno) -> [first message, count, all alike]

    def add(self, message, category, filename, lineno) -> None:
        """Count one warning (the arguments of :func:`warnings.showwarning`)."""
        text = " ".join(str(message).split())
        key = (category, filename, lineno)
        entry = self._entries.get(key)
        if entry is None:
            self._entries[key] = [text, 1, True]
        else:
            entry[1] += 1
            entry[2] = entry[2] and entry[0] == text

    def lines(self) -> list[str]:
        """One line per entry, in the order they first came: ``warning: <message>``, with
        ``(N times)`` where one message repeated or ``(and N more like it)`` where the messages
        of one place differ (the first is shown)."""
        out = []
        for text, count, alike in self._entries.values():
            if count == 1:
                out.append(f"warning: {text}")
            elif alike:
                out.append(f"warning: {text} ({count} times)")
            else:
                out.append(f"warning: {text} (and {count - 1} more like it)")
        return out


@contextlib.contextmanager
def command_terminal(verbose: bool = False, quiet: bool = False, file=None):
    """Show warnings and log records the way the ``lsdem`` command does, for the duration.

    Normal: every Python warning is counted (:class:`WarningTally`) and, when the block ends
    (also on an error or an interrupt), each is printed once as one line ``warning: <message>``,
    without its source line. Verbose: every warning is printed as it comes, in Python's full form
    (file, line, category, source line), and the project's loggers (:data:`PROJECT_LOGGERS`)
    print their debug records. Quiet: warnings are not shown. Filters that ignore a warning keep
    doing so; the filters, the warning hook and the loggers are restored afterwards.

    Parameters
    ----------
    verbose, quiet : bool
    file : file-like, optional
        Destination (default standard error at the time of writing).
    """
    tally = WarningTally()
    loggers = [logging.getLogger(name) for name in PROJECT_LOGGERS]
    levels = [logger.level for logger in loggers]
    handler = None
    with warnings.catch_warnings():
        # an old system TBB only makes numba use its OpenMP or workqueue threading layer instead
        warnings.filterwarnings("ignore", message="The TBB threading layer requires TBB version")
        # every occurrence reaches the hook (the filters before this one still apply)
        warnings.simplefilter("always", append=True)
        verbose = verbose and not quiet
        if verbose:
            handler = logging.StreamHandler(file)  # None: standard error
            handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
            for logger in loggers:
                logger.setLevel(logging.DEBUG)
                logger.addHandler(handler)

        def showwarning(message, category, filename, lineno, file_=None, line=None):
            if verbose:
                text = warnings.formatwarning(message, category, filename, lineno, line)
                print(text, end="", file=file or sys.stderr, flush=True)
            else:
                tally.add(message, category, filename, lineno)

        warnings.showwarning = showwarning
        try:
            yield tally
        finally:
            if handler is not None:
                for logger, level in zip(loggers, levels):
                    logger.removeHandler(handler)
                    logger.setLevel(level)
            if not quiet:
                for text in tally.lines():
                    print(text, file=file or sys.stderr, flush=True)
