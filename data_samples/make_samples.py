"""Regenerate every file of data_samples/ from a seed.

    python data_samples/make_samples.py [--seed 0] [--scenes]

Writes:

- ``sample_scan.tif``: CT-like phantom, 160^3 voxels, 16-bit, about 100 irregular grains
  (spheres, ellipsoids, superellipsoids, blocky grains), voxel size 10 um stored in the file;
  ``sample_truth.h5``: its ground-truth labels (dataset ``labels``);
- ``sample_library.h5``: the particle library extracted from the scan with the ground-truth
  labels, on a grid of 1.5 voxels (coarser than ``lsdem pipeline`` would choose, to keep the
  file small) with the node count it would choose;
- ``deposit.toml``, ``replay.toml``, ``oedometer.toml``: the built-in scenes on that library
  (``--scenes``: only these, from the templates of ``pipelines/scenes/``);
- ``tiny_scan.tif`` / ``tiny_truth.h5``: a 64^3 phantom of a few tens of grains, for quick tests.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import imaging
from imaging.extract import extract_library
from pipelines.resolution import choose_resolution
from pipelines.scene_spec import template_path

HERE = Path(__file__).resolve().parent

SAMPLE = {"shape": (160, 160, 160), "n_grains": 110, "size_range": (16.0, 40.0), "blur": 0.8, "noise": 0.05}
TINY = {"shape": (64, 64, 64), "n_grains": 30, "size_range": (12.0, 24.0), "blur": 0.8, "noise": 0.05}
VOXEL_SIZE = 1e-5


def make(name: str, spec: dict, seed: int, folder: Path = HERE):
    """Write ``<name>_scan.tif`` and ``<name>_truth.h5``; returns the phantom."""
    ph = imaging.make_phantom(
        spec["shape"],
        n_grains=spec["n_grains"],
        size_range=spec["size_range"],
        blur=spec["blur"],
        noise=spec["noise"],
        spacing=VOXEL_SIZE,
        seed=seed,
    )
    imaging.write_volume(folder / f"{name}_scan.tif", ph.volume)
    imaging.write_labels(folder / f"{name}_truth.h5", ph.labels, spacing=ph.volume.spacing)
    return ph


#: The built-in scenes written beside the sample library.
SCENES = ("deposit", "replay", "oedometer")


def sample_scene(kind: str) -> str:
    """The text of the built-in scene ``kind`` on the sample library."""
    text = template_path(kind).read_text()
    text = text.replace(
        'library = "library.h5"          # relative to this file; `lsdem pipeline` uses its own library',
        'library = "sample_library.h5"',
    )
    return text.replace('library = "library.h5"', 'library = "sample_library.h5"')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenes", action="store_true", help="rewrite only the scene files from the templates")
    args = parser.parse_args(argv)
    for kind in SCENES:
        (HERE / f"{kind}.toml").write_text(sample_scene(kind))
    if args.scenes:
        return
    ph = make("sample", SAMPLE, args.seed)
    make("tiny", TINY, args.seed + 1)
    res = choose_resolution(ph.labels, VOXEL_SIZE)
    lib = extract_library(ph.volume, ph.labels, grid_spacing=1.5 * VOXEL_SIZE, n_nodes=res.n_nodes, seed=args.seed)
    lib.save(HERE / "sample_library.h5")
    print(f"sample: {int(ph.labels.max())} grains, library of {len(lib)} shapes; tiny: written")
    for p in sorted(HERE.iterdir()):
        if p.is_file():
            print(f"{p.name:24s} {p.stat().st_size / 1e6:7.2f} MB")


if __name__ == "__main__":
    main()
