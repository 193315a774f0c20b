"""What importing the packages costs: no heavy optional library is loaded until it is used."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: Loaded on use only: open3d (mesh distance, node sampling; it needs system libraries and prints
#: a web-visualizer banner in Jupyter, with dash behind it), trimesh (meshes), matplotlib (plots),
#: torch (ml), scipy.stats (library comparison, segmentation scores), scipy.optimize and
#: scipy.integrate (the restitution relations of eqs. 3 and 5).
ON_USE = ("open3d", "dash", "trimesh", "matplotlib", "torch", "scipy.stats", "scipy.optimize", "scipy.integrate")


def _modules_after(code: str) -> set:
    probe = f"import json, sys\n{code}\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.splitlines()[-1]))


def test_importing_the_packages_and_the_command_loads_no_heavy_optional_library():
    loaded = _modules_after("import lsdem, imaging, pipelines, pipelines.cli")
    assert {"lsdem", "imaging", "pipelines", "pipelines.cli", "numba"} <= loaded
    assert loaded.isdisjoint(ON_USE), sorted(loaded.intersection(ON_USE))


def test_open3d_and_trimesh_load_when_a_shape_is_made():
    code = (
        "import lsdem\n"
        "ls = lsdem.LevelSet.ellipsoid([1.2e-3, 0.8e-3, 0.5e-3], spacing=1e-4)\n"
        "shape = lsdem.Shape.from_level_set(ls, n_nodes=60)\n"
        "assert len(shape.nodes) == 60"
    )
    loaded = _modules_after(code)
    assert {"open3d", "trimesh"} <= loaded
    assert "matplotlib" not in loaded and "torch" not in loaded
