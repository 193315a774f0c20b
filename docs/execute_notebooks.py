"""Execute the notebooks of docs/notebooks in place, keeping their outputs.

Each notebook runs with nbclient on the ``python3`` kernel (the interpreter running this script,
so run it from the project's virtual environment) in its own folder, as tests/docs/test_notebooks.py
runs it. The outputs (figures as PNG) are kept; what changes from one run to the next without the
results changing (execution timestamps, kernel and session ids) is removed so that a rerun gives a
small diff. Each file is replaced atomically.

Usage::

    python docs/execute_notebooks.py                     # every notebook
    python docs/execute_notebooks.py library_tour.ipynb  # the ones named
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import nbformat
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parent / "notebooks"
#: Seconds a cell may run.
TIMEOUT = 300
#: Notebook metadata that names the machine's kernel rather than the notebook's content.
VOLATILE_METADATA = ("widgets", "vscode")


def strip_volatile(nb: nbformat.NotebookNode) -> nbformat.NotebookNode:
    """Remove timestamps and ids of the run from ``nb`` (in place); return it."""
    for key in VOLATILE_METADATA:
        nb.metadata.pop(key, None)
    nb.metadata.get("kernelspec", {}).pop("env", None)
    for cell in nb.cells:
        cell.metadata.pop("execution", None)  # iopub/shell timestamps
        cell.metadata.pop("collapsed", None)
        cell.metadata.pop("scrolled", None)
        for out in cell.get("outputs", []):
            out.get("metadata", {}).pop("execution", None)
            out.get("metadata", {}).pop("transient", None)
            out.pop("transient", None)
    return nb


def execute(path: Path) -> nbformat.NotebookNode:
    """Run the notebook at ``path`` in its folder; the executed notebook (``path`` unchanged)."""
    nb = nbformat.read(path, as_version=4)
    NotebookClient(
        nb,
        timeout=TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
        record_timing=False,
    ).execute()
    return strip_volatile(nb)


def write_atomic(nb: nbformat.NotebookNode, path: Path) -> None:
    """Write ``nb`` to ``path`` through a temporary file in the same folder and a rename."""
    nbformat.validate(nb)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            nbformat.write(nb, f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="notebook file names in docs/notebooks (default: all)")
    args = parser.parse_args(argv)
    paths = [NOTEBOOKS / n for n in args.names] if args.names else sorted(NOTEBOOKS.glob("*.ipynb"))
    for path in paths:
        if not path.is_file():
            print(f"{path}: no such notebook", file=sys.stderr)
            return 1
    for path in paths:
        write_atomic(execute(path), path)
        print(f"{path.relative_to(NOTEBOOKS.parent.parent)}: {path.stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
