"""Every number in the tables of the HTML report carries its unit.

The rule, checked on the tables parsed with :mod:`html.parser`:

* A table's header row is its first row when that row is made of ``<th>`` cells; a ``<th>`` that
  starts a later row is that row's label and is not checked. A column header *states a unit* when
  it ends with ``(UNIT)``, UNIT one of :data:`UNITS` or ``-`` (dimensionless).
* Text inside ``<code>`` and ``<a>`` (commands, file names) is not read, nor are dates and
  times, version numbers, paths, and seeds (``NAME.seed = N``: a label, not a quantity).
* A *number* is a decimal literal not glued to a letter, a digit, ``.`` or ``^`` on its left (the
  50 of ``D50`` and the 3 of ``m^3`` are names). A *quantity with its unit* is a number, or a range
  or list of numbers joined by ``-``, ``/`` or ``to`` (``0.05-0.06``, ``1 / 2``), followed by one of
  :data:`UNITS` (``0.62 (-)``, ``3.7 s``, ``14 grains``, ``2.3 %``).
* A ``<td>`` cell passes when its column header states a unit, or when no number is left in it
  once its quantities with their units are taken out. Cells of the columns headed ``why`` and
  ``source`` quote the reasoning and the references of a choice in prose and are not checked.

So ``0.62`` under the header ``packing fraction`` fails, and passes as ``0.62 (-)`` or under
``packing fraction (-)``.
"""

import json
import re
import shutil
from html.parser import HTMLParser

import pytest

from pipelines.report import count, percent, quantity, write_report

#: What may follow a number as its unit: SI units, per cent and degrees, the dimensionless mark
#: ``(-)`` and ``x`` (times), counted things, and the lengths of the report (h: the grid spacing,
#: D, D50: grain diameters).
UNITS = (
    "m", "mm", "um", "m^2", "m^3", "s", "1/s", "m/s", "Pa", "N", "N/m", "N/m^1.5", "N/m^3", "kg", "kg/m^3", "J",
    "%", "deg", "(-)", "x", "grain", "grains", "node", "nodes", "cells", "steps", "layers", "voxel", "voxels",
    "h", "D", "D50",
)  # fmt: skip
_NUM = r"(?<![\w.^])[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_UNIT = "(?:" + "|".join(re.escape(u) for u in sorted(UNITS, key=len, reverse=True)) + r")(?![\w^/])"
_WITH_UNIT = re.compile(rf"{_NUM}(?:\s*(?:-|/|to)\s*{_NUM})*\s*{_UNIT}")
_NUMBER = re.compile(_NUM)
_HEADER_UNIT = re.compile(r"\((?:" + "|".join(re.escape(u) for u in (*UNITS, "-")) + r")\)\s*$")
_NOT_QUANTITIES = re.compile(
    "|".join(
        (
            r"\d{4}-\d{2}-\d{2}(?:[T ]\d{2}:\d{2}(?::\d{2})?)?(?:\s?[+-]\d{4})?",  # a date and time
            r"\b(?:lsdem|Python)\s+\d[\w.+-]*",  # a version
            r"\d+(?:\.\d+){2,}",  # a version
            r"(?:(?<=[\s(\[])|^)(?:/|~/|\./)\S*",  # a path
            r"\S+\.(?:h5|tif|tiff|toml|json|npz|npy|vtk|ply|pvd|raw|pt)\b",  # a file
            r"\bseed\s*=\s*\d+",  # a seed
        )
    )
)
PROSE_COLUMNS = ("why", "source")


class _Tables(HTMLParser):
    """The tables of a page: a list of tables, each a list of rows of ``(tag, text)`` cells."""

    def __init__(self):
        super().__init__()
        self.tables, self._cell, self._skip = [], None, 0

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = (tag, [])
        elif tag in ("code", "a"):
            self._skip += 1

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append((self._cell[0], "".join(self._cell[1]).strip()))
            self._cell = None
        elif tag in ("code", "a"):
            self._skip -= 1

    def handle_data(self, data):
        if self._cell is not None and not self._skip:
            self._cell[1].append(data)


def cells_without_units(page: str) -> list:
    """``(column header, cell text)`` of every ``<td>`` of ``page`` that breaks the module's rule."""
    parser = _Tables()
    parser.feed(page)
    bad = []
    for table in parser.tables:
        header = [text for _, text in table[0]] if table and all(tag == "th" for tag, _ in table[0]) else []
        for row in table[1:] if header else table:
            for col, (tag, text) in enumerate(row):
                head = header[col] if col < len(header) else ""
                if tag != "td" or head in PROSE_COLUMNS or _HEADER_UNIT.search(head):
                    continue
                left = _WITH_UNIT.sub(" ", _NOT_QUANTITIES.sub(" ", text))
                if _NUMBER.search(left):
                    bad.append((head, text))
    return bad


def _page(header: str, cell: str) -> str:
    return f"<table><tr><th>phase</th><th>{header}</th></tr><tr><td>settle</td><td>{cell}</td></tr></table>"


@pytest.mark.parametrize(
    "header, cell",
    [
        ("packing fraction", "0.62"),
        ("packing fraction", "0.62 and 3 m"),  # one number with its unit does not cover another
        ("packing fraction", "grid spacing h = 2e-05"),
        ("packing fraction (dimensionless)", "0.62"),  # not a unit of the list
        ("time step", "3.2e-06 ms2"),  # not a unit: glued to more letters
        ("", "1.5 / 2.5 / 3"),
    ],
)
def test_the_rule_refuses_a_number_without_a_unit(header, cell):
    assert cells_without_units(_page(header, cell)) == [(header, cell)]


@pytest.mark.parametrize(
    "header, cell",
    [
        ("packing fraction (-)", "0.62"),
        ("packing fraction", "0.62 (-)"),
        ("wall time (s)", "3.716"),
        ("value", "0.1337 mm / 0.1932 mm / 0.208 mm"),
        ("value", "0.05-0.06 voxel RMS, D50 = 7.1 cells, -0.46 %"),
        ("value", "kn 0.275 N/m, 2650 kg/m^3 at 0.3 1/s"),
        ("value", "2026-12-22 02:00:43 +0000 by lsdem 0.1.0 (Python 3.11.7) in /tmp/pytest-3/run"),
        ("value", "deposit.seed = 0, specimen.seed = 12"),
        ("why", "t_c / 25"),
        ("file", "<a href='sim/x.h5'>run1/trajectory_2.h5</a>"),
    ],
)
def test_the_rule_accepts_numbers_with_units_and_what_is_not_a_quantity(header, cell):
    assert cells_without_units(_page(header, cell)) == []


def test_the_formatting_helpers():
    assert quantity(2e-5, "m") == "2e-05 m"
    assert quantity(0.62, "-", ".2f") == "0.62 (-)"
    assert quantity(float("nan"), "s") == "n/a"
    assert count(1, "grain") == "1 grain" and count(14, "grain") == "14 grains"
    assert percent(0.0156) == "1.56 %"


def test_every_number_of_the_report_of_a_run_carries_its_unit(tiny_run):
    run, _ = tiny_run
    page = (run / "report.html").read_text()
    parser = _Tables()
    parser.feed(page)
    assert len(parser.tables) >= 8  # provenance, segmentation, metrics, library, simulation, phases, ...
    assert cells_without_units(page) == []
    for shown in ("grains</td>", "(-)</td>", " m</td>", " %</td>", "simulated time (s)", "packing fraction (-)"):
        assert shown in page, shown


def test_the_choices_of_every_scene_kind_carry_their_units(tiny_run, tmp_path):
    """The entries of ``chosen`` that the oedometer, replay and element-test scenes record, and the
    stiffness unit of the scene's normal law, in a copy of the run folder."""
    run = tmp_path / "run"
    shutil.copytree(tiny_run[0], run)
    path = run / "sim" / "simulation.json"
    summary = json.loads(path.read_text())
    summary["scene"]["material"]["normal_law"] = "hertz"
    servo = "stress servo on xx = 5000 Pa: capped at 0.3 1/s (inertial number 0.01)"
    summary["chosen"].update(
        {
            "relax_kn": {"value": 3.1e9, "law": "volumetric", "why": "contact stiffness 2 N/m at 2 % of D50"},
            "relax_max_time": 0.002,
            "oedometer": {"plate_start": 1e-3, "bed_height": 9e-4, "plate_speed": 0.01, "area": 4e-7},
            "consolidation": {
                "pressure": 5e3,
                "friction": 0.0,
                "rolling_friction": 0.0,
                "boundary": "periodic",
                "servo": servo,
                "max_rate": 0.3,
                "max_time": 0.05,
            },
            "triaxial": {"rate": 2.0, "inertial_number": 1e-3, "duration": 0.1, "servo": servo},
            "triaxial_summary": {"peak_ratio": 0.7},
        }
    )
    path.write_text(json.dumps(summary))
    page = write_report(run).read_text()
    assert cells_without_units(page) == []
    assert "N/m^1.5" in page and "3.1e+09 N/m^3 (volumetric law)" in page
    assert "pressure: 5000 Pa" in page and "plate speed: 0.01 m/s" in page and "max rate: 0.3 1/s" in page
    summary["chosen"]["new_setting"] = 0.5  # a number the report has no unit for is caught
    path.write_text(json.dumps(summary))
    assert cells_without_units(write_report(run).read_text()) == [("value", "0.5")]
