"""How the lsdem command shows warnings and log records (pipelines.console.command_terminal)."""

import io
import logging
import warnings

from pipelines.console import command_terminal


def _warn_per_grain(n):
    for label in range(1, n + 1):
        warnings.warn(f"shape label {label}: the grid is too coarse for this shape", UserWarning, stacklevel=1)


def _warn_same(n):
    for _ in range(n):
        warnings.warn("the time step is unsafe", RuntimeWarning, stacklevel=1)


def test_each_warning_is_one_line_once_with_a_count_when_the_command_ends():
    out = io.StringIO()
    with warnings.catch_warnings():
        warnings.resetwarnings()  # the warnings as a user's command meets them (not pytest's errors)
        before = warnings.showwarning
        with command_terminal(file=out):
            _warn_per_grain(11)
            _warn_same(3)
            warnings.warn("grains are not brighter than the pore space", UserWarning, stacklevel=1)
            assert out.getvalue() == ""  # gathered, not printed as they come
            _warn_same(1)
        assert out.getvalue().splitlines() == [
            "warning: shape label 1: the grid is too coarse for this shape (and 10 more like it)",
            "warning: the time step is unsafe (4 times)",
            "warning: grains are not brighter than the pore space",
        ]
        assert warnings.showwarning is before  # the hook was the command's only


def test_warnings_are_printed_when_the_command_fails():
    out = io.StringIO()
    with warnings.catch_warnings():
        warnings.resetwarnings()
        try:
            with command_terminal(file=out):
                _warn_same(2)
                raise KeyboardInterrupt
        except KeyboardInterrupt:
            pass
    assert out.getvalue() == "warning: the time step is unsafe (2 times)\n"


def test_quiet_hides_warnings():
    out = io.StringIO()
    with warnings.catch_warnings():
        warnings.resetwarnings()
        with command_terminal(quiet=True, file=out):
            _warn_same(2)
    assert out.getvalue() == ""


def test_ignored_warnings_stay_ignored():
    out = io.StringIO()
    with warnings.catch_warnings():
        warnings.resetwarnings()
        warnings.filterwarnings("ignore", message="the time step")
        with command_terminal(file=out):
            _warn_same(2)
            warnings.warn("The TBB threading layer requires TBB version 2021 update 6 or later", stacklevel=1)
    assert out.getvalue() == ""


def test_verbose_shows_every_warning_in_full_as_it_comes_and_the_debug_log():
    out = io.StringIO()
    logger = logging.getLogger("lsdem.engine.test_console")
    with warnings.catch_warnings():
        warnings.resetwarnings()
        with command_terminal(verbose=True, file=out):
            _warn_same(2)
            # Python's own form, at once and each time: file, line, category, source line
            lines = out.getvalue().splitlines()
            assert len(lines) == 4
            assert lines[0].endswith("test_console.py:17: RuntimeWarning: the time step is unsafe")
            assert lines[1].strip() == 'warnings.warn("the time step is unsafe", RuntimeWarning, stacklevel=1)'
            assert lines[2:] == lines[:2]
            logger.debug("pair list rebuilt")
            assert out.getvalue().splitlines()[4:] == ["DEBUG lsdem.engine.test_console: pair list rebuilt"]
    assert len(out.getvalue().splitlines()) == 5  # no summary after the block: each was shown already
    # the loggers are as before: the debug record is no longer handled
    assert logging.getLogger("lsdem").level == logging.NOTSET and not logging.getLogger("lsdem").handlers
    logger.debug("not shown")
    assert len(out.getvalue().splitlines()) == 5
