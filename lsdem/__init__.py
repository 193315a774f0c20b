"""lsdem: level-set discrete element simulation of granular materials from CT scans.

The core package: level-set shapes, particle libraries and the DEM engine. It imports nothing
else of the project and never imports torch.
"""

__version__ = "0.1.0"

from .engine.scene import EngineOptions, Material, MaterialPair, Output, Particles, Scene, TimeStep, Wall, place_random  # noqa: E402
from .engine.simulation import RunResult, Simulation  # noqa: E402
from .engine.state import State  # noqa: E402
from .errors import LibraryFormatError, LsdemError, SceneError, ShapeError, SimulationError  # noqa: E402
from .shapes.levelset import LevelSet  # noqa: E402
from .shapes.library import ParticleLibrary  # noqa: E402
from .shapes.packed import PackedLibrary, pack  # noqa: E402
from .shapes.pose import Pose  # noqa: E402
from .shapes.shape import Shape  # noqa: E402
from .shapes.stats import compare_libraries, library_stats  # noqa: E402

__all__ = [
    "LevelSet",
    "Shape",
    "ParticleLibrary",
    "PackedLibrary",
    "Pose",
    "pack",
    "library_stats",
    "compare_libraries",
    "Scene",
    "Material",
    "MaterialPair",
    "Particles",
    "Wall",
    "TimeStep",
    "Output",
    "EngineOptions",
    "place_random",
    "Simulation",
    "RunResult",
    "State",
    "LsdemError",
    "ShapeError",
    "LibraryFormatError",
    "SceneError",
    "SimulationError",
]
