"""Run time and peak memory of each imaging stage, and how they grow with the scan size.

    python benchmarks/bench_imaging.py [--sizes 128 256 384] [--workers 2]

For each size a phantom of touching grains (12 to 40 voxels across, about 500 grains at 256^3,
blur 0.8 voxel, noise 5 %) is written as a 16-bit TIFF, then timed stage by stage: read
(memory-mapped), preprocess (median denoise), segment (classical path), extract (level-set
shapes with 500 nodes, parallel over grains). Peak memory per stage is the tracemalloc peak of
this process (numpy allocations included) and, for extraction, the largest resident set of its
worker processes; both are given relative to the bytes of the input scan (target: under 8x).
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from imaging import extract_library, make_phantom, read_volume, segment, write_volume
from imaging.preprocess import denoise


def _stage(fn):
    tracemalloc.start()
    t0 = time.perf_counter()
    out = fn()
    seconds = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return out, seconds, peak


def run(size: int, workers: int, seed: int = 0) -> dict:
    n_grains = int(round(500 * (size / 256) ** 3))
    ph = make_phantom((size,) * 3, n_grains=n_grains, blur=0.8, noise=0.05, seed=seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scan.tif"
        write_volume(path, ph.volume)
        nbytes = ph.volume.data.nbytes
        vol, t_read, m_read = _stage(lambda: read_volume(path))
        vol = vol.replace(data=np.asarray(vol.data))  # read the memory map once, outside the timing
        clean, t_pre, m_pre = _stage(lambda: denoise(vol, "median"))
        seg, t_seg, m_seg = _stage(lambda: segment(clean))
        lib, t_ext, m_ext = _stage(lambda: extract_library(clean, seg.labels, n_nodes=500, workers=workers))
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    return {"size": size, "grains_true": int(ph.labels.max()), "grains_found": seg.n_grains, "shapes": len(lib),
            "input_MB": nbytes / 2**20,
            "seconds": {"read": t_read, "preprocess": t_pre, "segment": t_seg, "extract": t_ext},
            "peak_x_input": {"read": m_read / nbytes, "preprocess": m_pre / nbytes, "segment": m_seg / nbytes,
                             "extract": max(m_ext, children) / nbytes}}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 256, 384])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    rows = [run(s, args.workers) for s in args.sizes]
    print("| scan | grains (true / found / shapes) | input MB | read s | preprocess s | segment s | extract s "
          "| peak / input: read, preprocess, segment, extract |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |")
    for r in rows:
        s, m = r["seconds"], r["peak_x_input"]
        print(f"| {r['size']}^3 | {r['grains_true']} / {r['grains_found']} / {r['shapes']} | {r['input_MB']:.0f} "
              f"| {s['read']:.2f} | {s['preprocess']:.1f} | {s['segment']:.1f} | {s['extract']:.1f} "
              f"| {m['read']:.2f}, {m['preprocess']:.1f}, {m['segment']:.1f}, {m['extract']:.1f} |")


if __name__ == "__main__":
    main()
