"""Compiled variants of one Python kernel, written once.

Numba keys its on-disk cache by the function's file and name, not by the compile options or the
globals it froze, so two variants of one function (serial and parallel, or with other module
constants) need two names: :func:`variant` gives a copy of the function under a new name,
optionally with some of its globals replaced.
"""

from __future__ import annotations

import types


def variant(func, name: str, constants: dict | None = None):
    """A copy of the Python function ``func`` called ``name``, with ``constants`` replacing globals.

    Parameters
    ----------
    func : function
        A plain Python function (the body of a kernel, not yet jitted).
    name : str
        Name and qualified name of the copy (its own Numba cache entry).
    constants : dict, optional
        Globals of ``func`` to replace in the copy (Numba freezes globals at compile time).
    """
    env = func.__globals__ if not constants else dict(func.__globals__, **constants)
    f = types.FunctionType(func.__code__, env, name, func.__defaults__, func.__closure__)
    f.__qualname__ = name
    f.__doc__ = func.__doc__
    return f
