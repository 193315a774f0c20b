"""Build the HTML API reference of lsdem, imaging, ml and pipelines with pdoc.

Usage::

    python docs/build_api.py            # writes docs/api/ (one folder per package, index.html)
    python docs/build_api.py -o OUT     # elsewhere

The docstrings are numpydoc; pdoc renders them as such. Importing ``ml`` imports torch, so the
build takes a few seconds longer than the other packages.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

#: Packages documented, in the order of the dependency layers.
PACKAGES = ("lsdem", "imaging", "ml", "pipelines")

ROOT = Path(__file__).resolve().parents[1]


def build(output: Path | str = ROOT / "docs" / "api", packages=PACKAGES) -> Path:
    """Write the HTML reference of ``packages`` into ``output``.

    Parameters
    ----------
    output : Path or str
        Folder; ``output/index.html``, ``output/<package>.html`` and
        ``output/<package>/<module>.html`` for every public module.
    packages : sequence of str

    Returns
    -------
    Path
        The output folder.
    """
    import matplotlib

    matplotlib.use("Agg")  # pdoc imports every module while rendering; no display is needed
    import pdoc
    import pdoc.render

    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    output = Path(output)
    pdoc.render.configure(
        docformat="numpy", show_source=True, footer_text="lsdem: level-set DEM of granular materials from CT scans"
    )
    pdoc.pdoc(*modules(packages), output_directory=output)
    return output


def modules(packages=PACKAGES) -> list[str]:
    """The packages and their public submodules (a package with ``__all__`` would otherwise
    list only the names in it, and its modules, such as ``lsdem.analysis``, get no page)."""
    import importlib
    import pkgutil

    names = []
    for package in packages:
        names.append(package)
        path = importlib.import_module(package).__path__
        names += [f"{package}.{m.name}" for m in pkgutil.iter_modules(path) if not m.name.startswith("_")]
    return names


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=str(ROOT / "docs" / "api"), help="output folder")
    args = parser.parse_args(argv)
    out = build(args.output)
    print(f"API reference written to {out / 'index.html'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
