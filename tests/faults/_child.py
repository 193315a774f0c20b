"""The processes that the fault tests start: the ``lsdem`` command with a point to stop at, or a
batch of commands each under a file-size limit.

``python _child.py run ARGS...``
    Runs ``lsdem ARGS...``. With ``FAULT_HOLD=NAME`` in the environment, the command stops
    just before it renames a complete temporary file to ``NAME`` (in :func:`lsdem.atomic.atomic_path`,
    the moment at which a file is complete but not yet in place): it writes its process id to
    ``FAULT_MARKER`` and waits until ``FAULT_GO`` exists (or forever, to be killed there). From then
    on every other thread that places a file waits too, so that nothing more is finished while held
    (a study's worker thread would otherwise finish its next run).

``python _child.py batch JOBS.json``
    Runs each job of the list in this one process, with SIGXFSZ ignored (a write past the limit
    then fails with EFBIG instead of killing the process) and the soft ``RLIMIT_FSIZE`` set to the
    job's ``limit`` (bytes): a disk that is full for every file larger than that. A job is
    ``{"argv": [...]}`` (an ``lsdem`` command) or ``{"code": "..."}`` (Python; ``setup`` code
    runs first without the limit). Before each job ``=== job K ===`` is printed on both
    streams and after it ``=== job K exit N ===`` on standard output; standard output and error
    are pipes, which the limit does not touch.
"""

import json
import os
import resource
import signal
import sys
import threading
import time
import traceback
from pathlib import Path

HOLD_TIMEOUT_S = 300.0


def _hold_at(name: str, marker: str, go: str | None) -> None:
    import lsdem.atomic as atomic

    real = atomic.os
    held = threading.Event()

    class _Os:
        def __getattr__(self, attr):
            return getattr(real, attr)

        def replace(self, src, dst):
            if Path(dst).name == name or held.is_set():
                if not held.is_set():
                    held.set()
                    Path(marker).write_text(str(os.getpid()))
                deadline = time.monotonic() + HOLD_TIMEOUT_S
                while not (go and Path(go).exists()):
                    if time.monotonic() > deadline:
                        raise SystemExit(f"_child: held at {name} for {HOLD_TIMEOUT_S} s, never released")
                    time.sleep(0.02)
            return real.replace(src, dst)

    atomic.os = _Os()


def _lsdem(argv) -> int:
    from pipelines.cli import app

    try:
        app(argv, prog_name="lsdem")
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    return 0


def _python(job) -> int:
    from lsdem.errors import LsdemError

    scope = {}
    try:
        exec(job["code"], scope)
    except LsdemError as exc:
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 0


def batch(path) -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    _, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    jobs = json.loads(Path(path).read_text())
    for k, job in enumerate(jobs):
        for stream in (sys.stdout, sys.stderr):
            print(f"=== job {k} ===", file=stream, flush=True)
        if job.get("setup"):
            exec(job["setup"], {})
        resource.setrlimit(resource.RLIMIT_FSIZE, (job["limit"], hard))
        try:
            code = _lsdem(job["argv"]) if "argv" in job else _python(job)
        except BaseException:  # an error that the command let through: shown as Python would
            traceback.print_exc()
            code = 99
        finally:
            resource.setrlimit(resource.RLIMIT_FSIZE, (hard, hard))
        sys.stderr.flush()
        print(f"=== job {k} exit {code} ===", flush=True)


if __name__ == "__main__":
    mode, *rest = sys.argv[1:]
    if mode == "batch":
        batch(rest[0])
    else:
        if os.environ.get("FAULT_HOLD"):
            _hold_at(os.environ["FAULT_HOLD"], os.environ["FAULT_MARKER"], os.environ.get("FAULT_GO"))
        sys.exit(_lsdem(rest))
