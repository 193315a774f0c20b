"""lsdem: level-set discrete element simulation of granular materials from CT scans.

The core package: level-set shapes, particle libraries and the DEM engine. It imports nothing
else of the project and never imports torch.
"""

__version__ = "0.1.0"

from .errors import LibraryFormatError, LsdemError, SceneError, ShapeError, SimulationError  # noqa: E402
from .levelset import LevelSet  # noqa: E402
from .library import ParticleLibrary  # noqa: E402
from .packed import PackedLibrary, pack  # noqa: E402
from .pose import Pose  # noqa: E402
from .scene import (EngineOptions, Material, MaterialPair, Output, Particles, Scene, TimeStep,  # noqa: E402
                    Wall, place_random)
from .shape import Shape  # noqa: E402
from .simulation import RunResult, Simulation  # noqa: E402
from .state import State  # noqa: E402
from .stats import compare_libraries, library_stats  # noqa: E402

__all__ = [
    "LevelSet", "Shape", "ParticleLibrary", "PackedLibrary", "Pose", "pack",
    "library_stats", "compare_libraries",
    "Scene", "Material", "MaterialPair", "Particles", "Wall", "TimeStep", "Output", "EngineOptions",
    "place_random", "Simulation", "RunResult", "State",
    "LsdemError", "ShapeError", "LibraryFormatError", "SceneError", "SimulationError",
]
