"""Cost of a step in the quasi-static shearing phase of the triaxial scene.

    python benchmarks/bench_quasi_static.py                     # CT-like grains, N = 500
    python benchmarks/bench_quasi_static.py --count 1000 --warm 3000
    PYTHONPATH=OTHER_CHECKOUT python benchmarks/bench_quasi_static.py   # the same specimen, other code

Grains: the CT-like superellipsoids of ``bench_engine.py`` (8 shapes, 1000 nodes, grid d/20),
drawn ``--count`` times into the ``triaxial`` scene (pipelines/scenes/triaxial.toml: periodic
cell, stiffness number 1000, friction 0.5, inertial number 1e-3; placed at a solid fraction of
0.08, not 0.15, since bounding spheres of elongated grains fill 2-3 x their volume).

1. The specimen is consolidated once by the scene's own phase (isotropic servo to 100 kPa) and
   cached in ``benchmarks/out/cache`` (positions, orientations, cell matrix), so two checkouts
   time the same specimen.
2. The triaxial phase's simulation is built from it as the scene builds it and run ``--warm``
   steps into the shearing (the grains start at rest), then ``--steps`` steps are timed on one
   thread and on all (best of 3), with the contacts per grain, the pairs the coherence proof
   skipped and the share of node clusters skipped inside the pairs checked.

Prints a markdown table row per thread count.
"""

from __future__ import annotations

import argparse
import hashlib
import tempfile
import time
import warnings
from pathlib import Path

import bench_engine as BE
import numba
import numpy as np
from _machine import machine

import lsdem

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CACHE = HERE / "out" / "cache"


def specimen_spec(out: Path, count: int):
    """The triaxial scene on the CT-like library, written into ``out``."""
    from pipelines.scene_spec import load_scene_file

    library = out / "ct_library.h5"
    if not library.exists():
        lsdem.ParticleLibrary(BE.shapes("ct"), provenance={"source": "bench_engine CT-like superellipsoids"}).save(
            library
        )
    text = (ROOT / "pipelines" / "scenes" / "triaxial.toml").read_text()
    text = text.replace('library = "library.h5"', f'library = "{library}"')
    text = text.replace('count = "auto"', f"count = {count}")
    # elongated grains: their bounding spheres fill 2-3 x their volume, so place them looser
    text = text.replace("initial_fraction = 0.15", "initial_fraction = 0.08")
    scene = out / "triaxial.toml"
    scene.write_text(text)
    return load_scene_file(scene)


def consolidated(spec, count: int, out: Path):
    """Positions, orientations, shape ids and cell matrix of the consolidated specimen (cached)."""
    from pipelines.console import Reporter
    from pipelines.element_phases import consolidate
    from pipelines.scene_kinds import scene_kind
    from pipelines.simulate import start

    tag = hashlib.sha1(f"ct-triaxial-{count}-v1".encode()).hexdigest()[:10]
    path = CACHE / f"triaxial_ct_{count}_{tag}.npz"
    if path.exists():
        return dict(np.load(path))
    library = scene_kind("triaxial").library(spec, lsdem.ParticleLibrary.load(spec.library))
    run = start(spec, library, out, Reporter(quiet=True))
    t0 = time.perf_counter()
    consolidate(run)
    st = run.sim.state
    data = {
        "shape_id": st.shape_id,
        "position": st.position,
        "quaternion": st.quaternion,
        "h": run.sim.cell.h.copy(),
        "consolidation_s": time.perf_counter() - t0,
    }
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez(path, **data)
    return data


def shearing(spec, data, out: Path, parallel: bool):
    """The triaxial phase's simulation on the consolidated specimen, as the scene builds it."""
    from lsdem.engine.cell import Servo
    from pipelines import builders as B
    from pipelines.console import Reporter
    from pipelines.element_phases import _density, _rate, cell_scene
    from pipelines.scene_kinds import scene_kind
    from pipelines.simulate import start

    library = scene_kind("triaxial").library(spec, lsdem.ParticleLibrary.load(spec.library))
    s = start(spec, library, out, Reporter(quiet=True)).setup
    con, sec = spec.sections["consolidation"], spec.sections["triaxial"]
    p = float(con["pressure"])
    inertial = float(sec["inertial_number"])
    rate = _rate(inertial, p, _density(spec), s.scales.d50)
    servo = Servo(max_inertial_number=10.0 * inertial, tolerance=float(con["tolerance"]))
    loading = {"rate": np.diag([0.0, 0.0, -rate]), "stress": {"xx": p, "yy": p}}
    particles = lsdem.Particles.at(
        data["shape_id"], data["position"], orientation=data["quaternion"], material=B.MATERIAL
    )
    scene = cell_scene(
        s, particles, data["h"], float(s.material.friction), s.material.rolling_friction, loading, servo, continued=True
    )
    return lsdem.Simulation(scene, s.library.packed, parallel=parallel)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=500)
    ap.add_argument("--warm", type=int, default=2000, help="steps into the shearing before timing")
    ap.add_argument("--steps", type=int, default=100)
    args = ap.parse_args()
    print(machine())
    print(f"lsdem from {Path(lsdem.__file__).parent}")
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        out = Path(tmp)
        spec = specimen_spec(out, args.count)
        data = consolidated(spec, args.count, out)
        threads = numba.config.NUMBA_NUM_THREADS
        print(f"\n### Triaxial shearing, CT-like grains, N = {args.count}, after {args.warm} steps\n")
        print(
            "| threads | us/grain-step | contacts/grain | pairs | pairs skipped | clusters skipped | axial strain | load |"
        )
        print("|---|---|---|---|---|---|---|---|")
        sim = shearing(spec, data, out, parallel=True)
        sim.step(args.warm)
        for t in sorted({1, threads}):
            numba.set_num_threads(t)
            co = sim.coherence
            c0, s0 = co.checked, co.skipped
            per = BE.timed(sim, args.steps)
            frac = co.skipped_cluster_fraction(sim.margin) if hasattr(co, "skipped_cluster_fraction") else float("nan")
            skipped = (co.skipped - s0) / max(co.skipped - s0 + co.checked - c0, 1)
            strain = -np.log(sim.cell.h[2, 2] / data["h"][2, 2])
            print(
                f"| {t} | {per / args.count * 1e6:.2f} | {2 * sim.contact_count() / args.count:.2f} | {len(sim.pair_i)} "
                f"| {100 * skipped:.0f} % | {100 * frac:.0f} % | {100 * strain:.2f} % | {BE.load():.2f} |"
            )
        numba.set_num_threads(threads)


if __name__ == "__main__":
    main()
