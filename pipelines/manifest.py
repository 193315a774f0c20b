"""The manifest of a run folder: which stages have finished, with what options and outputs.

``run/manifest.json`` is rewritten atomically after every finished stage, so an interrupted
pipeline leaves the record of its last finished stage intact and resumes from the next one.
A stage counts as finished when the manifest lists it and every output it names still exists.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from lsdem.atomic import atomic_path

from .errors import PipelineError

#: Version of the manifest layout.
MANIFEST_VERSION = 1
MANIFEST_NAME = "manifest.json"
#: The lock of a run folder while a run uses it (holds the process id).
LOCK_NAME = ".lsdem.lock"


def sweep_temporaries(folder) -> list[Path]:
    """Remove the temporary files an interrupted run left in ``folder`` and below: the
    ``.NAME.xxxx.tmp`` files of :func:`lsdem.atomic.atomic_path` (safe only while the folder's
    lock is held, so that no running writer owns one); returns the removed paths."""
    removed = []
    for path in Path(folder).rglob(".*.tmp"):
        if path.is_file():
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


class RunLock:
    """An exclusive lock of a run folder for one run at a time (``flock`` on :data:`LOCK_NAME`).

    A second run on the folder, from another process or the same one, is refused with the
    process id of the holder; the lock goes with the process (a killed run leaves none behind).
    Without ``fcntl`` (not POSIX) nothing is locked.
    """

    def __init__(self, folder):
        self.path = Path(folder) / LOCK_NAME
        self.fd = None
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise PipelineError(
                f"{self.path.parent}: another lsdem run (process {holder}) is using this run folder; wait for it "
                "to finish or give another output folder"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self.fd = fd

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


class Manifest:
    """Finished stages of a run folder.

    Parameters
    ----------
    folder : str or Path
        The run folder (created when needed).
    options : dict
        The options of this run (JSON-serialisable). A folder made with other options is
        refused unless ``restart`` is given.
    restart : bool
        Forget the stages recorded in the folder and start again.

    The manifest holds the folder's :class:`RunLock` from its creation to :meth:`release` (or the
    end of a ``with`` block, or of the process), and sweeps the temporary files that an
    interrupted run left (:attr:`swept`).
    """

    def __init__(self, folder, options: dict, restart: bool = False):
        self.folder = Path(folder)
        self.path = self.folder / MANIFEST_NAME
        self.options = json.loads(json.dumps(options))
        self.stages: dict = {}
        self.provenance = [provenance()]
        self.lock = RunLock(self.folder)
        try:
            self.swept = sweep_temporaries(self.folder)
            if self.path.exists() and not restart:
                self._resume()
        except BaseException:
            self.release()
            raise

    def _resume(self) -> None:
        data = self._read()
        self.provenance = list(data.get("provenance", [])) + self.provenance
        if data.get("options") != self.options:
            old = data.get("options") or {}
            before, now = old.get("inputs", {}), self.options.get("inputs", {})
            changed = sorted(p for p in set(before) & set(now) if before[p] != now[p])
            if changed and all(old.get(k) == v for k, v in self.options.items() if k != "inputs"):
                raise PipelineError(
                    f"{self.path}: {', '.join(changed)} changed since the run folder was made (size or modification "
                    "time): its results would be stale; give --restart to redo them, or another output folder"
                )
            diff = sorted(k for k in set(old) | set(self.options) if old.get(k) != self.options.get(k))
            raise PipelineError(
                f"{self.path}: the run folder was made with other options ({', '.join(diff)} "
                "differ); use another output folder or --restart"
            )
        self.stages = dict(data.get("stages", {}))

    def release(self) -> None:
        """Release the folder's lock (the manifest stays readable)."""
        self.lock.release()

    def __enter__(self) -> Manifest:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def _read(self) -> dict:
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError) as exc:  # truncated, not JSON, not text
            raise PipelineError(f"{self.path}: unreadable run manifest ({exc}); use --restart") from None
        if not isinstance(data, dict) or data.get("version") != MANIFEST_VERSION:
            raise PipelineError(f"{self.path}: not a run manifest of version {MANIFEST_VERSION}; use --restart")
        return data

    def done(self, stage: str) -> bool:
        """True when ``stage`` finished and all its outputs exist."""
        entry = self.stages.get(stage)
        return bool(entry) and all((self.folder / p).exists() for p in entry.get("outputs", []))

    def record(self, stage: str, outputs, wall_s: float, info: dict | None = None) -> None:
        """Mark ``stage`` finished (outputs relative to the run folder) and save the manifest."""
        self.stages[stage] = {
            "outputs": [str(p) for p in outputs],
            "wall_s": float(wall_s),
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "info": info or {},
        }
        self.save()

    def forget(self, stage: str) -> None:
        """Mark ``stage`` (and nothing else) unfinished."""
        if self.stages.pop(stage, None) is not None:
            self.save()

    def info(self, stage: str) -> dict:
        """What a finished stage recorded."""
        return dict(self.stages.get(stage, {}).get("info", {}))

    def save(self) -> Path:
        data = {
            "version": MANIFEST_VERSION,
            "options": self.options,
            "stages": self.stages,
            "provenance": self.provenance,
        }
        with atomic_path(self.path) as tmp:
            Path(tmp).write_text(json.dumps(data, indent=2, default=_jsonable))
        return self.path


def input_fingerprints(paths) -> dict:
    """``{path: [size in bytes, modification time in ns]}`` of the input files (a folder: of its
    files, summed and latest), so that a run folder made from another content of the same path
    is not resumed as if it were the same (None entries are skipped)."""
    out = {}
    for p in paths:
        if p is None:
            continue
        path = Path(p)
        if path.is_dir():
            files = [f for f in path.rglob("*") if f.is_file()]
            stats = [f.stat() for f in files]
            out[str(path.resolve())] = [
                sum(st.st_size for st in stats),
                max((st.st_mtime_ns for st in stats), default=0),
            ]
        elif path.is_file():
            st = path.stat()
            out[str(path.resolve())] = [st.st_size, st.st_mtime_ns]
    return out


def provenance() -> dict:
    """Who made a run now: the lsdem version, the command line, the time, the working folder and
    the Python version (one entry per start of the run; a resumed run adds one)."""
    import platform
    import shlex
    import sys

    from lsdem import __version__

    argv = list(sys.argv)
    if argv and Path(argv[0]).name in ("lsdem", "__main__.py", "cli.py"):
        argv[0] = "lsdem"
    return {
        "lsdem_version": __version__,
        "command": shlex.join(argv),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "cwd": str(Path.cwd()),
        "python": platform.python_version(),
    }


def read_manifest(folder) -> dict:
    """The manifest of a run folder as a dict; PipelineError if there is none."""
    path = Path(folder) / MANIFEST_NAME
    if not path.is_file():
        raise PipelineError(
            f"{path}: no run manifest (is {folder} a run folder written by `lsdem pipeline` or `lsdem simulate`?)"
        )
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:  # truncated, not JSON, not text
        raise PipelineError(f"{path}: unreadable run manifest ({exc})") from None
    if not isinstance(data, dict):
        raise PipelineError(f"{path}: not a run manifest (a JSON {type(data).__name__}, not an object)")
    return data


def _jsonable(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def write_json(path, data) -> Path:
    """Write ``data`` as JSON atomically (numpy scalars and arrays allowed)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(data, indent=2, default=_jsonable))
    return path
