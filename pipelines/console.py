"""Messages and progress bars of the pipelines, at three levels: quiet, normal, verbose.

Every long stage shows a rich progress bar (on standard error, so that standard output stays
clean for what the user asked for) unless the reporter is quiet.
"""

from __future__ import annotations

import contextlib
import sys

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
