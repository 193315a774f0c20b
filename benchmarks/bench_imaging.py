"""Run time and peak memory of each imaging stage, and how they grow with the scan size.

    python benchmarks/bench_imaging.py [--sizes 128 256 384] [--workers 2] [--no-extract] [--quality]

For each size a phantom of touching grains (12 to 40 voxels across, about 500 grains at 256^3,
blur 0.8 voxel, noise 5 %) is written as a 16-bit TIFF, then timed stage by stage: read
(memory-mapped), preprocess (median denoise), segment (classical path), extract (level-set
shapes with 500 nodes, parallel over grains). Peak memory per stage is the tracemalloc peak of
this process (numpy allocations included) and, for extraction, the largest resident set of its
worker processes; both are given relative to the bytes of the input scan (target: under 8x).
On Linux the growth of this process's resident set during segmentation (peak reset through
/proc/self/clear_refs) is given too: it also sees memory that tracemalloc does not (the edt
package's, numba's). A second table splits the classical segmentation into its steps: time, and
the tracemalloc peak of everything held since the segmentation started, over the input bytes.
The kernels are compiled on a small phantom first, so no stage pays for compilation.
``--quality`` adds the segmentation's scores against the ground truth (imaging.compare_labels)
for each phantom and for data_samples/sample_scan.tif.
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
from imaging.io import read_labels
from imaging.metrics import compare_labels
from imaging.preprocess import denoise


def _proc_status(field: str) -> int | None:
    """A /proc/self/status memory field in bytes (None off Linux)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _rss_growth(fn):
    """Result of fn() and the growth of the resident set at its peak over its start (bytes), or
    None where the peak cannot be reset."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # resets VmHWM to the current resident set
    except OSError:
        return fn(), None
    start = _proc_status("VmRSS")
    out = fn()
    peak = _proc_status("VmHWM")
    return out, (None if start is None or peak is None else peak - start)


def segment_steps(volume) -> list[tuple[str, float, int]]:
    """(step, seconds, tracemalloc peak bytes since the start) of the classical segmentation."""
    rows = []
    tracemalloc.start()
    t = [time.perf_counter()]

    def step(name):
        now = time.perf_counter()
        rows.append((name, now - t[0], tracemalloc.get_traced_memory()[1]))
        tracemalloc.reset_peak()
        t[0] = time.perf_counter()

    segment(volume, on_step=step)
    tracemalloc.stop()
    return rows


def _stage(fn):
    tracemalloc.start()
    t0 = time.perf_counter()
    out = fn()
    seconds = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return out, seconds, peak


def _scores(labels, truth) -> dict:
    s = compare_labels(labels, truth)
    return {
        "found": f"{s['n_pred']} / {s['n_truth']}",
        "f1_75": s["f1"][0.75],
        "f1_9": s["f1"][0.9],
        "are": s["adapted_rand_error"],
        "under": s["undersegmented"],
        "over": s["oversegmented"],
    }


def run(size: int, workers: int, seed: int = 0, extract: bool = True, quality: bool = False) -> dict:
    n_grains = int(round(500 * (size / 256) ** 3))
    ph = make_phantom((size,) * 3, n_grains=n_grains, blur=0.8, noise=0.05, seed=seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scan.tif"
        write_volume(path, ph.volume)
        nbytes = ph.volume.data.nbytes
        vol, t_read, m_read = _stage(lambda: read_volume(path))
        vol = vol.replace(data=np.asarray(vol.data))  # read the memory map once, outside the timing
        clean, t_pre, m_pre = _stage(lambda: denoise(vol, "median"))
        (seg, t_seg, m_seg), rss_seg = _rss_growth(lambda: _stage(lambda: segment(clean)))
        steps = segment_steps(clean)
        if extract:
            lib, t_ext, m_ext = _stage(lambda: extract_library(clean, seg.labels, n_nodes=500, workers=workers))
        else:
            lib, t_ext, m_ext = (), float("nan"), float("nan")
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    return {
        "size": size,
        "grains_true": int(ph.labels.max()),
        "grains_found": seg.n_grains,
        "shapes": len(lib),
        "input_MB": nbytes / 2**20,
        "input_dtype": str(clean.data.dtype),
        "seconds": {"read": t_read, "preprocess": t_pre, "segment": t_seg, "extract": t_ext},
        "peak_x_input": {
            "read": m_read / nbytes,
            "preprocess": m_pre / nbytes,
            "segment": m_seg / nbytes,
            "extract": max(m_ext, children) / nbytes,
        },
        "segment_rss_x_input": None if rss_seg is None else rss_seg / nbytes,
        "segment_steps": [(name, sec, peak / nbytes) for name, sec, peak in steps],
        "quality": _scores(seg.labels, ph.labels) if quality else None,
    }


def _warm_up():
    """Compile the numba kernels (cached on disk) outside every measurement."""
    ph = make_phantom((40, 40, 40), n_grains=8, size_range=(12, 16), seed=1)
    segment(ph.volume)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 256, 384])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-extract", action="store_true", help="skip the extraction stage")
    parser.add_argument("--quality", action="store_true", help="score the segmentations against the truth")
    args = parser.parse_args(argv)
    _warm_up()
    rows = [run(s, args.workers, extract=not args.no_extract, quality=args.quality) for s in args.sizes]
    print(
        "| scan | grains (true / found / shapes) | input MB | read s | preprocess s | segment s | extract s "
        "| peak / input: read, preprocess, segment, extract |"
    )
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |")
    for r in rows:
        s, m = r["seconds"], r["peak_x_input"]
        ext_s, ext_m = ("-", "-") if args.no_extract else (f"{s['extract']:.1f}", f"{m['extract']:.1f}")
        print(
            f"| {r['size']}^3 | {r['grains_true']} / {r['grains_found']} / {r['shapes']} | {r['input_MB']:.0f} "
            f"| {s['read']:.2f} | {s['preprocess']:.1f} | {s['segment']:.1f} | {ext_s} "
            f"| {m['read']:.2f}, {m['preprocess']:.1f}, {m['segment']:.1f}, {ext_m} |"
        )
    print()
    names = [name for name, _, _ in rows[0]["segment_steps"]]
    print(
        "| scan | input | segment: resident-set growth / input | "
        + " | ".join(f"{n} s, peak / input" for n in names)
        + " |"
    )
    print("| --- | --- | ---: | " + " | ".join("---:" for _ in names) + " |")
    for r in rows:
        rss = r["segment_rss_x_input"]
        cells = " | ".join(f"{sec:.2f}, {x:.1f}" for _, sec, x in r["segment_steps"])
        print(f"| {r['size']}^3 | {r['input_dtype']} | {'-' if rss is None else f'{rss:.1f}'} | {cells} |")

    if args.quality:
        sample = Path(__file__).resolve().parents[1] / "data_samples"
        scan = read_volume(sample / "sample_scan.tif")
        quality = [(f"{r['size']}^3 phantom", r["quality"]) for r in rows]
        quality.append(("sample_scan.tif", _scores(segment(scan).labels, read_labels(sample / "sample_truth.h5"))))
        print()
        print("| scan | grains found / true | F1@0.75 | F1@0.9 | adapted Rand error | over | under |")
        print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
        for name, q in quality:
            print(
                f"| {name} | {q['found']} | {q['f1_75']:.3f} | {q['f1_9']:.3f} | {q['are']:.3f} | {q['over']} "
                f"| {q['under']} |"
            )


if __name__ == "__main__":
    main()
