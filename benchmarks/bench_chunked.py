"""Time per stage and peak memory of the block-wise segmentation against the in-memory path.

    python benchmarks/bench_chunked.py [--size 256] [--tile 1] [--chunks 128] [--halo 32] [--workers 2] [--local]

A phantom of touching grains (12 to 40 voxels across, 500 grains per 256^3, blur 0.8 voxel, noise
5 %, 16-bit; with ``--tile T`` repeated T times along each axis, for a scan T^3 times larger) is
written to a .npy file; then, each in a fresh process so that each peak is its own:

- *in memory*: the file is read into memory and segmented by :func:`imaging.segment` (classical
  path), step by step;
- *chunked*: the file (memory-mapped) is written as a zarr store in chunks of ``--chunks``
  (:func:`imaging.chunked.to_zarr`), then segmented by
  :func:`imaging.chunked_segment.segment_chunked` on ``--workers`` dask threads, step by step;
  with ``--local`` also on a ``dask.distributed.LocalCluster`` of ``--workers`` processes.

Peak memory is the largest resident set (``resource.getrusage``, ``ru_maxrss``) of the process
and, on the cluster, of each worker process, against the resident set after the imports (the
baseline: numba, scikit-image, dask). The chunked labels are compared with the in-memory ones
chunk by chunk (voxels that differ).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np
from _machine import machine

MB = 1024.0 * 1024.0


def _rss_now() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024 / MB
    return float("nan")


def _maxrss() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def _steps():
    rows, t = [], [time.perf_counter()]

    def step(name):
        now = time.perf_counter()
        rows.append((name, now - t[0]))
        t[0] = now

    return rows, step


def _warm_up():
    """Compile the numba kernels (cached on disk) outside every measurement."""
    from imaging import make_phantom, segment

    ph = make_phantom((40, 40, 40), n_grains=8, size_range=(12, 16), seed=1)
    segment(ph.volume)


def child_phantom(args):
    from imaging import make_phantom

    n_grains = int(round(500 * (args.size / 256) ** 3))
    ph = make_phantom((args.size,) * 3, n_grains=n_grains, blur=0.8, noise=0.05, seed=args.seed)
    data = np.tile(ph.volume.data, (args.tile,) * 3) if args.tile > 1 else ph.volume.data
    np.save(Path(args.tmp) / "scan.npy", data)
    return {"n_grains": len(ph.grains) * args.tile**3, "shape": list(data.shape)}


def child_memory(args):
    from imaging import Volume, segment

    _warm_up()
    base = _rss_now()
    data = np.load(Path(args.tmp) / "scan.npy")
    rows, step = _steps()
    t0 = time.perf_counter()
    seg = segment(Volume(data, spacing=1e-5), on_step=step)
    total = time.perf_counter() - t0
    np.save(Path(args.tmp) / "labels.npy", seg.labels)
    return {"base_mb": base, "peak_mb": _maxrss(), "total_s": total, "steps": rows, "n_grains": seg.n_grains}


def child_chunked(args):
    from imaging.chunked import to_zarr
    from imaging.chunked_segment import segment_chunked

    _warm_up()
    client = None
    cluster = None
    if args.local:
        from distributed import Client, LocalCluster

        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
        client.run(_warm_up)
    base = _rss_now()
    workers_base = client.run(_rss_now) if client is not None else {}
    data = np.load(Path(args.tmp) / "scan.npy", mmap_mode="r")
    t0 = time.perf_counter()
    store = to_zarr(data, Path(args.tmp) / "scan.zarr", chunks=args.chunks, spacing=1e-5)
    t_write = time.perf_counter() - t0
    rows, step = _steps()
    t0 = time.perf_counter()
    seg = segment_chunked(
        store, Path(args.tmp) / "labels.zarr", halo=args.halo, client=client, n_workers=args.workers, on_step=step
    )
    total = time.perf_counter() - t0
    out = {
        "base_mb": base,
        "peak_mb": _maxrss(),
        "write_s": t_write,
        "total_s": total,
        "steps": rows,
        "n_grains": seg.n_grains,
        "faces_differing": seg.info["chunked_faces_differing"],
    }
    if client is not None:
        out["workers_base_mb"] = list(workers_base.values())
        out["workers_peak_mb"] = list(client.run(_maxrss).values())
        client.close()
        cluster.close()
    reference = np.load(Path(args.tmp) / "labels.npy", mmap_mode="r")
    labels = seg.labels
    differ = 0
    for index in np.ndindex(*labels.numblocks):
        block = labels.blocks[index].compute()
        box = tuple(slice(i * c, i * c + n) for i, c, n in zip(index, labels.chunksize, block.shape))
        differ += int(np.count_nonzero(block != reference[box]))
    out["voxels_differing"] = differ
    return out


def _child(kind, args):
    cmd = [sys.executable, __file__, "--child", kind, "--tmp", args.tmp, "--size", str(args.size)]
    cmd += ["--chunks", str(args.chunks), "--halo", str(args.halo), "--workers", str(args.workers)]
    cmd += ["--seed", str(args.seed), "--tile", str(args.tile)]
    cmd += ["--local"] if args.local and kind == "chunked-local" else []
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{kind} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--chunks", type=int, default=128)
    parser.add_argument("--halo", type=int, default=32)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tile", type=int, default=1, help="repeat the phantom TILE times along each axis")
    parser.add_argument("--local", action="store_true", help="also run on a LocalCluster of worker processes")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--tmp", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        fn = {"phantom": child_phantom, "memory": child_memory, "chunked": child_chunked}
        print(json.dumps(fn["chunked" if args.child.startswith("chunked") else args.child](args)))
        return
    print(f"machine: {machine(load=True)}; {time.strftime('%Y-%m-%d %H:%M')}")
    with tempfile.TemporaryDirectory() as tmp:
        args.tmp = tmp
        ph = _child("phantom", args)
        side = args.size * args.tile
        scan_mb = side**3 * 2 / MB
        tiled = f" ({args.size}^3 phantom tiled {args.tile}^3 times)" if args.tile > 1 else ""
        print(
            f"scan {side}^3 uint16{tiled} ({scan_mb:.0f} MB), {ph['n_grains']} grains; "
            f"chunks {args.chunks}^3, halo {args.halo}"
        )
        runs = {"in memory": _child("memory", args), f"chunked, {args.workers} threads": _child("chunked", args)}
        if args.local:
            runs[f"chunked, LocalCluster {args.workers} processes"] = _child("chunked-local", args)
    print("\n| run | total s | steps (s) | peak RSS MB | over baseline MB | / scan | grains | voxels differing |")
    print("| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |")
    for name, r in runs.items():
        steps = ", ".join(f"{n} {s:.1f}" for n, s in r["steps"])
        if "write_s" in r:
            steps = f"to_zarr {r['write_s']:.1f}, " + steps
        over = r["peak_mb"] - r["base_mb"]
        extra = ""
        if "workers_peak_mb" in r:
            w = [p - b for p, b in zip(r["workers_peak_mb"], r["workers_base_mb"])]
            extra = f" (workers: peak {max(r['workers_peak_mb']):.0f}, over baseline {max(w):.0f})"
        print(
            f"| {name} | {r['total_s']:.1f} | {steps} | {r['peak_mb']:.0f}{extra} | {over:.0f} | {over / scan_mb:.1f} | "
            f"{r['n_grains']} | {r.get('voxels_differing', 0)} |"
        )


if __name__ == "__main__":
    main()
