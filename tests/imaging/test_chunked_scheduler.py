"""The block-wise segmentation against a dask.distributed scheduler started on its own.

A scheduler and two single-threaded worker processes are started with dask's own command-line
entry points on the loopback interface, as on a cluster; ``segment_chunked`` is given only the
scheduler's address. The labels must equal the in-memory path's.
"""

import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from imaging.chunked import to_zarr
from imaging.chunked_segment import segment_chunked
from imaging.phantom import make_phantom
from imaging.segment import segment


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def scheduler_address():
    """``tcp://127.0.0.1:PORT`` of a scheduler with two worker processes, stopped afterwards."""
    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port)]
            + ["--dashboard-address", ":0", "--no-show"],
            **quiet,
        )
    ]
    try:
        worker = [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1"]
        worker += ["--dashboard-address", ":0", "--no-nanny"]
        procs += [subprocess.Popen(worker, **quiet) for _ in range(2)]
        deadline = time.monotonic() + 60
        while True:  # until both workers have joined
            try:
                with Client(address, timeout=5) as client:
                    if len(client.scheduler_info()["workers"]) == 2:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail("the scheduler and its two workers did not start within 60 s")
            time.sleep(0.5)
        yield address
    finally:
        for p in procs[::-1]:  # the workers, then the scheduler: test processes, no graceful close
            p.kill()
        for p in procs:
            p.wait()


def test_a_scheduler_started_separately_gives_the_labels_of_the_in_memory_path(scheduler_address, tmp_path):
    ph = make_phantom((48, 48, 48), n_grains=12, size_range=(12, 18), seed=2)
    reference = segment(ph.volume)
    store = to_zarr(ph.volume, tmp_path / "scan.zarr", chunks=24)
    result = segment_chunked(store, tmp_path / "labels.zarr", halo=16, client=scheduler_address)
    seg = result.to_segmentation()
    assert np.array_equal(seg.labels, reference.labels)
    assert np.array_equal(seg.border_flags, reference.border_flags)
    assert seg.info["n_grains"] == reference.info["n_grains"] > 5
