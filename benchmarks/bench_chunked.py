"""Time per stage and peak memory of the block-wise segmentation against the in-memory path, and
of the whole block-wise run (scan store, segmentation, extraction) on a ``LocalCluster``.

    python benchmarks/bench_chunked.py [--size 256] [--tile 1] [--scale 1] [--chunks 128] [--halo 32] \
        [--workers 2] [--local] [--classifier] [--end-to-end] [--work DIR]

A phantom of touching grains (12 to 40 voxels across, 500 grains per 256^3, blur 0.8 voxel, noise
5 %, 16-bit; with ``--scale S`` grains and contact overlap S times larger and S^3 times fewer, for
the same packing; with ``--tile T`` repeated T times along each axis, for a scan T^3 times larger)
is made in a process of its own and written to a .npy file (memory-mapped, tile by tile). Then,
each in a fresh process so that each peak is its own:

- *in memory*: the file is read into memory and segmented by :func:`imaging.segment` (classical
  path), step by step;
- *chunked*: the file (memory-mapped) is written as a zarr store in chunks of ``--chunks``
  (:func:`imaging.chunked.to_zarr`), then segmented by
  :func:`imaging.chunked_segment.segment_chunked` on ``--workers`` dask threads, step by step;
  with ``--local`` also on a ``dask.distributed.LocalCluster`` of ``--workers`` processes.

With ``--classifier`` both take the classifier path of the default model (in memory: one step).

Peak memory is the largest resident set (``resource.getrusage``, ``ru_maxrss``) of the process
and, on the cluster, of each worker process, against the resident set after the imports (the
baseline: numba, scikit-image, dask). The chunked labels are compared with the in-memory ones
chunk by chunk (voxels that differ).

With ``--end-to-end`` only the block-wise run of ``lsdem pipeline --chunked`` is measured, for
example on a 1024^3 scan of about 4000 grains 24 to 80 voxels across::

    python benchmarks/bench_chunked.py --size 512 --tile 2 --scale 2 --end-to-end --chunks 128 --halo 64 --workers 2

(grains up to 80 voxels long need a halo above 48: the watershed's face check fails with halos 32
and 40 on the 256^3 phantom of ``--scale 2`` and with 48 on the 512^3 one; 64 passes) on a
``LocalCluster`` of ``--workers`` processes (one thread each, loopback, no dashboard; its
scheduler runs in the driver process, as in the pipeline), the workers warmed up on a small
phantom first (imports and numba kernels): the memory-mapped scan written to a zarr store
(:func:`imaging.chunked.to_zarr`, in the driver), the classical segmentation block by block
(:func:`imaging.chunked_segment.segment_chunked`, the pipeline's threshold) and the extraction
of every grain into a library .h5 (:func:`imaging.chunked_extract.extract_library_chunked`, the
grid spacing and surface nodes chosen by :func:`pipelines.resolution.resolution_from_counts` as
the pipeline's extract stage does, for its default scene). Printed as JSON and markdown tables:

- the wall time of each stage (the extraction split into its first pass over the chunks, the
  grains, built and assembled into the library, and the library's save) and of the cluster's
  start and warm-up;
- the grains of the phantom, found by the segmentation and extracted; the library's file size;
- the peak over time of the resident memory summed over the process tree of the driver (client
  and scheduler, the worker processes, multiprocessing's resource tracker): ``VmRSS`` (shared
  library pages counted once per process) and ``RssAnon`` (without the file-backed pages, e.g.
  of the memory-mapped scan) of ``/proc/<pid>/status``, sampled every 0.2 s from a thread, per
  stage, against the 16-bit scan's bytes (target: at most 2 x), and over the processes warmed
  up; each process's peak (sampled, and its own ``ru_maxrss``), with the worker pids the cluster
  reports, each checked to be among those sampled;
- the worker-seconds per chunk of the segmentation and of the extraction's first pass and per
  grain of the extraction, and from them the time of a 2048^3 scan of the same packing on N
  workers (N = 2, 16, 64), as a formula.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import threading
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


def _classifier(args):
    """The default classifier where ``--classifier`` asks for its path, else None."""
    if not args.classifier:
        return None
    from ml.train_default import load_default_model

    return load_default_model()


def _warm_up(classifier=None):
    """Compile the numba kernels (cached on disk) outside every measurement."""
    from imaging import make_phantom, segment

    ph = make_phantom((40, 40, 40), n_grains=8, size_range=(12, 16), seed=1)
    segment(ph.volume)
    if classifier is not None:
        segment(ph.volume, classifier=classifier, max_entropy=1.0)


def child_phantom(args):
    """Make the phantom and write it, tiled, to ``scan.npy`` (memory-mapped, one tile at a time)."""
    from imaging import make_phantom

    n_grains = int(round(500 * (args.size / 256) ** 3 / args.scale**3))
    size_range = (12.0 * args.scale, 40.0 * args.scale)
    ph = make_phantom(
        (args.size,) * 3,
        n_grains=n_grains,
        size_range=size_range,
        overlap=1.0 * args.scale,
        blur=0.8,
        noise=0.05,
        seed=args.seed,
    )
    data = ph.volume.data
    out = np.lib.format.open_memmap(
        Path(args.tmp) / "scan.npy", mode="w+", dtype=data.dtype, shape=tuple(n * args.tile for n in data.shape)
    )
    for index in np.ndindex(*(args.tile,) * 3):
        out[tuple(slice(i * n, (i + 1) * n) for i, n in zip(index, data.shape))] = data
    out.flush()
    return {
        "n_grains": len(ph.grains) * args.tile**3,
        "n_grains_wanted": n_grains * args.tile**3,
        "shape": list(out.shape),
        "size_range": list(size_range),
    }


def child_memory(args):
    from imaging import Volume, segment

    classifier = _classifier(args)
    _warm_up(classifier)
    base = _rss_now()
    data = np.load(Path(args.tmp) / "scan.npy")
    rows, step = _steps()
    t0 = time.perf_counter()
    if classifier is not None:  # the classifier path's steps are not reported one by one in memory
        seg = segment(Volume(data, spacing=1e-5), classifier=classifier)
        rows.append((f"all ({seg.path_used})", time.perf_counter() - t0))
    else:
        seg = segment(Volume(data, spacing=1e-5), on_step=step)
    total = time.perf_counter() - t0
    np.save(Path(args.tmp) / "labels.npy", seg.labels)
    return {"base_mb": base, "peak_mb": _maxrss(), "total_s": total, "steps": rows, "n_grains": seg.n_grains}


def child_chunked(args):
    from imaging.chunked import to_zarr
    from imaging.chunked_segment import segment_chunked

    classifier = _classifier(args)
    _warm_up(classifier)
    client = None
    cluster = None
    if args.local:
        from distributed import Client, LocalCluster

        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
        client.run(_warm_up, classifier)
    base = _rss_now()
    workers_base = client.run(_rss_now) if client is not None else {}
    data = np.load(Path(args.tmp) / "scan.npy", mmap_mode="r")
    t0 = time.perf_counter()
    store = to_zarr(data, Path(args.tmp) / "scan.zarr", chunks=args.chunks, spacing=1e-5)
    t_write = time.perf_counter() - t0
    rows, step = _steps()
    t0 = time.perf_counter()
    seg = segment_chunked(
        store, Path(args.tmp) / "labels.zarr", halo=args.halo, client=client, n_workers=args.workers, on_step=step,
        classifier=classifier,
    )  # fmt: skip
    total = time.perf_counter() - t0
    out = {
        "base_mb": base,
        "peak_mb": _maxrss(),
        "write_s": t_write,
        "total_s": total,
        "steps": rows,
        "n_grains": seg.n_grains,
        "path": seg.path_used,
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


def _proc_status(pid) -> tuple[float, float] | None:
    """(VmRSS, RssAnon) of process `pid` in MB, or None when it is gone."""
    rss = anon = 0.0
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    rss = int(line.split()[1]) * 1024 / MB
                elif line.startswith("RssAnon:"):
                    anon = int(line.split()[1]) * 1024 / MB
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    return rss, anon


class TreeSampler(threading.Thread):
    """Resident memory of this process and all its descendants, sampled every `interval` s.

    Keeps the peak over time of the sum over the processes (``VmRSS``, and ``RssAnon``: without
    the file-backed pages, e.g. of a memory-mapped scan) per stage (:attr:`stage`), and the peak
    of each process.
    """

    def __init__(self, interval: float = 0.2):
        super().__init__(daemon=True)
        import psutil  # a dependency of distributed

        self.root = psutil.Process()
        self.interval = interval
        self.stage = "start"
        self.stages: dict[str, dict] = {}
        self.procs: dict[int, dict] = {}
        self.n_samples = 0
        self._stop_event = threading.Event()
        self._lock = threading.Lock()  # samples are taken by this thread and at the stages' ends

    def sample(self) -> None:
        """Read the resident sets of the process tree once and update the peaks."""
        with self._lock:
            self._sample()

    def _sample(self) -> None:
        import psutil

        try:
            pids = [self.root.pid] + [p.pid for p in self.root.children(recursive=True)]
        except psutil.Error:
            return
        total = anon = 0.0
        for pid in pids:
            got = _proc_status(pid)
            if got is None:
                continue
            total, anon = total + got[0], anon + got[1]
            proc = self.procs.setdefault(pid, {"peak_mb": 0.0, "peak_anon_mb": 0.0, "cmd": _cmd(pid)})
            proc["peak_mb"] = max(proc["peak_mb"], got[0])
            proc["peak_anon_mb"] = max(proc["peak_anon_mb"], got[1])
        stage = self.stages.setdefault(
            self.stage, {"start_mb": total, "start_anon_mb": anon, "peak_mb": 0.0, "peak_anon_mb": 0.0, "n_procs": 0}
        )
        stage["peak_mb"] = max(stage["peak_mb"], total)
        stage["peak_anon_mb"] = max(stage["peak_anon_mb"], anon)
        stage["n_procs"] = max(stage["n_procs"], len(pids))
        self.n_samples += 1

    def run(self) -> None:
        while not self._stop_event.wait(self.interval):
            self.sample()

    def stop(self) -> None:
        self._stop_event.set()
        self.join()
        self.sample()


def _cmd(pid) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")[-80:]
    except OSError:
        return "?"


def _warm_up_worker():
    """Compile (or load from numba's cache) the kernels of the segmentation and of the extraction,
    and import what a grain's build imports (open3d, lsdem)."""
    from imaging import extract_library, make_phantom, segment

    ph = make_phantom((40, 40, 40), n_grains=8, size_range=(12, 16), seed=1)
    seg = segment(ph.volume)
    extract_library(ph.volume, seg.labels, n_nodes=50, workers=1)
    return os.getpid()


def _disk_mb(path) -> float:
    path = Path(path)
    if path.is_file():
        return path.stat().st_size / MB
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / MB


def child_end_to_end(args):
    """The block-wise run of ``lsdem pipeline --chunked`` (scan store, segmentation, extraction)
    on a LocalCluster, with the resident memory of the process tree sampled throughout."""
    from distributed import Client, LocalCluster

    import lsdem
    from imaging.chunked import store_attrs, to_zarr
    from imaging.chunked_extract import extract_library_chunked
    from imaging.chunked_segment import segment_chunked
    from pipelines.resolution import resolution_from_counts

    tmp = Path(args.tmp)
    sampler = TreeSampler()
    sampler.start()
    times = {}
    marks = {"t": time.perf_counter()}

    def stage(name):
        """End the stage running (its wall time) and start `name`."""
        now = time.perf_counter()
        times[sampler.stage] = now - marks["t"]
        sampler.sample()  # the last state of the stage ending, then the first of the next
        sampler.stage, marks["t"] = name, now
        sampler.sample()

    stage("cluster start")
    cluster = LocalCluster(
        n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None, host="127.0.0.1"
    )
    client = Client(cluster)
    stage("warm-up")
    worker_pids = client.run(_warm_up_worker)
    workers_warm_mb = client.run(_rss_now)
    stage("to_zarr")
    data = np.load(tmp / "scan.npy", mmap_mode="r")
    scan_bytes = data.nbytes
    store = to_zarr(data, tmp / "scan.zarr", chunks=args.chunks, spacing=1e-5)
    del data  # unmaps the file: its pages leave the driver's resident set
    stage("segment")
    seg_steps, seg_step = _steps()
    seg = segment_chunked(
        store, tmp / "labels.zarr", halo=args.halo, threshold="iso50", client=client, on_step=seg_step
    )
    stage("extract: first pass")
    voxel_size = float(store_attrs(store)["spacing"].min())
    chosen = {}

    def resolution(counts):
        # as pipelines.chunked_stages.extract_stage_chunked, for the default scene (deposit)
        chosen["res"] = res = resolution_from_counts(counts, voxel_size, None, None, False)
        stage("extract: grains")
        return res.grid_spacing, res.n_nodes

    save = lsdem.ParticleLibrary.save

    def timed_save(self, *a, **k):
        stage("extract: save")
        return save(self, *a, **k)

    lsdem.ParticleLibrary.save = timed_save  # to time the save apart from the grains
    try:
        library = extract_library_chunked(
            store, seg.store, client=client, output=tmp / "library.h5", resolution=resolution
        )
    finally:
        lsdem.ParticleLibrary.save = save
    stage("end")
    workers_maxrss = client.run(_maxrss)
    workers_after = client.run(os.getpid)
    client.close()
    cluster.close()
    sampler.stop()
    del sampler.stages["end"], times["start"]
    res = chosen["res"]
    roles = {pid: f"worker {addr}" for addr, pid in worker_pids.items()}
    roles[os.getpid()] = "driver (client + scheduler)"
    procs = []
    for pid, p in sorted(sampler.procs.items()):
        role = roles.get(pid, "worker (restarted?)" if "spawn_main" in p["cmd"] else p["cmd"].strip())
        if "resource_tracker" in p["cmd"]:
            role = "multiprocessing resource tracker"
        procs.append({"pid": pid, "role": role, **{k: v for k, v in p.items() if k != "cmd"}})
    for row in procs:
        if row["pid"] == os.getpid():
            row["maxrss_mb"] = _maxrss()
        for addr, pid in worker_pids.items():
            if row["pid"] == pid:
                row["maxrss_mb"] = workers_maxrss[addr]
                row["warm_mb"] = workers_warm_mb[addr]
    return {
        "scan_mb": scan_bytes / MB,
        "shape": list(store_attrs(store)["shape"]),
        "times": times,
        "segment_steps": seg_steps,
        "memory": sampler.stages,
        "n_samples": sampler.n_samples,
        "processes": procs,
        "worker_pids": sorted(worker_pids.values()),
        "workers_unchanged": sorted(worker_pids.values()) == sorted(workers_after.values()),
        "workers_sampled": all(pid in sampler.procs for pid in worker_pids.values()),
        "n_chunks": int(np.prod(seg.labels.numblocks)),
        "n_grains_found": seg.n_grains,
        "n_grains_extracted": len(library),
        "computed_blocks": seg.info["chunked"]["computed_blocks"],
        "faces_differing": seg.info["chunked_faces_differing"],
        "grid_spacing_um": res.grid_spacing * 1e6,
        "n_nodes": res.n_nodes,
        "d50_voxels": res.d50_voxels,
        "cells_per_d50": res.cells_per_d50,
        "resolution_reasons": res.reasons,
        "library_mb": _disk_mb(tmp / "library.h5"),
        "scan_store_mb": _disk_mb(tmp / "scan.zarr"),
        "labels_store_mb": _disk_mb(tmp / "labels.zarr"),
    }


def _child(kind, args):
    cmd = [sys.executable, __file__, "--child", kind, "--tmp", args.tmp, "--size", str(args.size)]
    cmd += ["--chunks", str(args.chunks), "--halo", str(args.halo), "--workers", str(args.workers)]
    cmd += ["--seed", str(args.seed), "--tile", str(args.tile), "--scale", str(args.scale)]
    cmd += ["--local"] if args.local and kind == "chunked-local" else []
    cmd += ["--classifier"] if args.classifier else []
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{kind} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _comparison(args, scan_mb):
    """The in-memory / chunked segmentation comparison (without ``--end-to-end``)."""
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


def _projection(r, args, side, target: int = 2048) -> dict:
    """Worker-seconds per chunk and per grain, and the time of a `target`^3 scan on N workers.

    A stage's worker-seconds are its wall time times the workers (an upper bound of the work: a
    worker waiting for the driver counts). The scan's write and the library's save run in the
    driver and are taken as proportional to the voxels; the segmentation (its repairs included)
    and the extraction's first pass as proportional to the chunks, the grains' build to the
    grains, at the same packing, block edge, halo and surface nodes per grain.
    """
    t, w = r["times"], args.workers
    volume = (target / side) ** 3
    chunks = math.ceil(target / args.chunks) ** 3
    grains = r["n_grains_extracted"] * volume
    seg = t["segment"] * w / r["n_chunks"]
    first = t["extract: first pass"] * w / r["n_chunks"]
    grain = t["extract: grains"] * w / max(r["n_grains_extracted"], 1)
    serial = (t["to_zarr"] + t["extract: save"]) * volume
    formula = (
        f"T({target}^3, N) = {serial:.0f} s [to_zarr + save, in the driver, x {volume:.0f} voxels] "
        f"+ ({chunks} chunks x ({seg:.2f} + {first:.2f}) s + {grains:.0f} grains x {grain:.3f} s) / N"
    )
    parallel = chunks * (seg + first) + grains * grain
    return {
        "s_per_chunk_segment": seg,
        "s_per_chunk_first_pass": first,
        "s_per_grain": grain,
        "formula": formula,
        "projected_s": {n: serial + parallel / n for n in (2, 16, 64)},
    }


#: The stages from the scan file to the library (not the cluster's start and warm-up).
MEASURED = ("to_zarr", "segment", "extract: first pass", "extract: grains", "extract: save")


def _end_to_end(args, ph, scan_mb, side):
    """Run and print the block-wise run of ``lsdem pipeline --chunked`` (``--end-to-end``)."""
    r = _child("end-to-end", args)
    r["phantom_grains"] = ph["n_grains"]
    r["projection"] = _projection(r, args, side)
    mem = r["memory"]
    base = mem["to_zarr"]["start_mb"]  # all processes, warmed up, before the scan is read
    peak = max(mem[name]["peak_mb"] for name in MEASURED)
    peak_anon = max(mem[name]["peak_anon_mb"] for name in MEASURED)
    r.update(peak_mb=peak, peak_anon_mb=peak_anon, base_mb=base, peak_over_scan=peak / scan_mb)
    print(json.dumps(r))
    n = max(r["n_grains_extracted"], 1)
    print(
        f"\ngrains: {ph['n_grains']} in the phantom, {r['n_grains_found']} found, {r['n_grains_extracted']} extracted; "
        f"grid spacing {r['grid_spacing_um']:.3g} um, {r['n_nodes']} nodes per grain (D50 {r['d50_voxels']:.1f} "
        f"voxels); library {r['library_mb']:.1f} MB ({1024 * r['library_mb'] / n:.0f} kB per grain); stores: scan "
        f"{r['scan_store_mb']:.0f} MB, labels {r['labels_store_mb']:.0f} MB; {r['n_chunks']} chunks "
        f"({max(math.ceil(side / args.chunks) - 2, 0) ** 3} interior), blocks computed {r['computed_blocks']}, "
        f"faces differing {r['faces_differing']}"
    )
    print(
        f"worker pids {r['worker_pids']}: all sampled {r['workers_sampled']}, none restarted "
        f"{r['workers_unchanged']}; {r['n_samples']} samples of the process tree"
    )
    print(
        "\n| stage | wall s | peak RSS MB, all processes | over the warmed-up processes | without file pages "
        "(RssAnon) | peak / scan | processes |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name, t in r["times"].items():
        m = mem[name]
        steps = ""
        if name == "segment":
            steps = " (" + ", ".join(f"{n} {s:.1f}" for n, s in r["segment_steps"]) + ")"
        over = f"{m['peak_mb'] - base:.0f}" if name in MEASURED else ""
        print(
            f"| {name}{steps} | {t:.1f} | {m['peak_mb']:.0f} | {over} | {m['peak_anon_mb']:.0f} | "
            f"{m['peak_mb'] / scan_mb:.2f} | {m['n_procs']} |"
        )
    total = sum(r["times"][name] for name in MEASURED)
    verdict = "within" if peak <= 2 * scan_mb else "OVER"
    print(
        f"| **scan file to library** | **{total:.1f}** | **{peak:.0f}** | **{peak - base:.0f}** | "
        f"**{peak_anon:.0f}** | **{peak / scan_mb:.2f}** | |\n\npeak over all processes {peak:.0f} MB "
        f"({base:.0f} MB of it the processes warmed up) = {peak / scan_mb:.2f} x the 16-bit scan's {scan_mb:.0f} MB: "
        f"{verdict} the target of 2 x"
    )

    def mb(p, key):
        return f"{p[key]:.0f}" if key in p else "-"

    print("\n| pid | process | peak RSS MB (sampled) | peak RssAnon MB | ru_maxrss MB | after warm-up MB |")
    print("| ---: | --- | ---: | ---: | ---: | ---: |")
    for p in r["processes"]:
        print(
            f"| {p['pid']} | {p['role']} | {p['peak_mb']:.0f} | {p['peak_anon_mb']:.0f} | {mb(p, 'maxrss_mb')} | "
            f"{mb(p, 'warm_mb')} |"
        )
    proj = r["projection"]
    print(
        f"\nper chunk of {args.chunks}^3 (halo {args.halo}): segmentation {proj['s_per_chunk_segment']:.2f} s, "
        f"extraction's first pass {proj['s_per_chunk_first_pass']:.2f} s; per grain ({r['n_nodes']} nodes, D50 "
        f"{r['cells_per_d50']:.0f} cells) {proj['s_per_grain']:.3f} s (worker-seconds: wall x {args.workers} "
        f"workers)\n{proj['formula']}\n"
        + ", ".join(f"N = {n}: {s / 60:.1f} min" for n, s in proj["projected_s"].items())
        + " (perfect scaling of the tasks assumed; the driver's reductions and the repairs' decisions are serial)"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--chunks", type=int, default=128)
    parser.add_argument("--halo", type=int, default=32)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tile", type=int, default=1, help="repeat the phantom TILE times along each axis")
    parser.add_argument(
        "--scale", type=float, default=1.0, help="grains SCALE times larger and SCALE^3 times fewer (same packing)"
    )
    parser.add_argument("--local", action="store_true", help="also run on a LocalCluster of worker processes")
    parser.add_argument(
        "--classifier", action="store_true", help="the classifier path (default model), in memory and block-wise"
    )
    parser.add_argument(
        "--end-to-end",
        action="store_true",
        help="measure only the block-wise scan store, segmentation and extraction on a LocalCluster",
    )
    parser.add_argument("--work", default=None, help="folder of the temporary files (default: the system's)")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--tmp", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        fn = {
            "phantom": child_phantom,
            "memory": child_memory,
            "chunked": child_chunked,
            "end-to-end": child_end_to_end,
        }
        print(json.dumps(fn["chunked" if args.child.startswith("chunked") else args.child](args)))
        return
    print(f"machine: {machine(load=True)}; {time.strftime('%Y-%m-%d %H:%M')}")
    with tempfile.TemporaryDirectory(dir=args.work) as tmp:
        args.tmp = tmp
        ph = _child("phantom", args)
        side = args.size * args.tile
        scan_mb = side**3 * 2 / MB
        tiled = f" ({args.size}^3 phantom tiled {args.tile}^3 times)" if args.tile > 1 else ""
        lo, hi = ph["size_range"]
        print(
            f"scan {side}^3 uint16{tiled} ({scan_mb:.0f} MB), {ph['n_grains']} grains of {lo:g}-{hi:g} voxels "
            f"({ph['n_grains_wanted']} wanted); chunks {args.chunks}^3, halo {args.halo}"
        )
        if args.end_to_end:
            _end_to_end(args, ph, scan_mb, side)
        else:
            _comparison(args, scan_mb)


if __name__ == "__main__":
    main()
