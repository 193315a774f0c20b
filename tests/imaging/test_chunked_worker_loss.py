"""A worker process of a ``dask.distributed`` cluster lost while the block-wise segmentation runs.

A ``LocalCluster`` of two single-threaded worker processes (loopback only); one marker task ends
its worker's process (``os._exit``) the first time a marker task runs anywhere (a marker file
makes it once). The scheduler either reschedules the lost task (its default: a task may lose 3
workers) and the run completes with the in-memory labels, or, allowed no loss, the run fails with
:class:`imaging.chunked.WorkerLostError` in one line and leaves the label store incomplete; a run
again resumes from the blocks done.
"""

import os
import sys
import time

import numpy as np
import psutil
import pytest

from imaging.chunked import WorkerLostError, open_chunked, to_zarr
from imaging.chunked_segment import segment_chunked
from imaging.errors import ScanFormatError
from imaging.phantom import make_phantom
from imaging.segment import segment


def _exit_once_in_a_marker_task(marker):
    """In a worker: the first marker task to run (of any worker, by `marker`) ends the process."""
    import imaging.chunked_segment as cs

    real = getattr(cs, "_real_markers_task", cs._markers_task)
    cs._real_markers_task = real

    def exit_once(*args):
        try:
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL))
        except FileExistsError:
            return real(*args)
        os._exit(1)  # a worker lost mid-task: no clean-up, no reply

    cs._markers_task = exit_once


def _running(pid) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_a_worker_lost_mid_run_fails_in_one_line_or_is_rescheduled(tmp_path):
    import cloudpickle
    from distributed import Client, LocalCluster

    ph = make_phantom((48, 48, 48), n_grains=12, size_range=(12, 18), seed=2)
    reference = segment(ph.volume)
    store = to_zarr(ph.volume, tmp_path / "scan.zarr", chunks=24)  # 8 blocks
    out = tmp_path / "labels.zarr"
    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this file
    pids = set()
    try:
        with (
            LocalCluster(
                n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1", dashboard_address=":0"
            ) as cluster,
            Client(cluster) as client,
        ):
            pids |= set(client.run(os.getpid).values())
            allowed = cluster.scheduler.allowed_failures
            assert allowed >= 1  # dask's default: a task may lose a worker and run again

            # allowed no loss: one line naming the task, the store left incomplete
            cluster.scheduler.allowed_failures = 0
            client.run(_exit_once_in_a_marker_task, str(tmp_path / "exited-1"))
            with pytest.raises(
                WorkerLostError, match=r"failed: 1 worker died running it, the last tcp://127\.0\.0\.1:\d+"
            ) as caught:
                segment_chunked(store, out, halo=16, client=client)
            assert "\n" not in str(caught.value) and "run again to resume" in str(caught.value)
            assert (tmp_path / "exited-1").exists()
            with pytest.raises(ScanFormatError, match="incomplete"):
                open_chunked(out)

            # the nanny replaces the lost worker; with the default allowance the next loss is
            # rescheduled and the run completes, resuming from the blocks of the failed run
            cluster.scheduler.allowed_failures = allowed
            client.wait_for_workers(2, timeout=30)
            pids |= set(client.run(os.getpid).values())
            client.run(_exit_once_in_a_marker_task, str(tmp_path / "exited-2"))
            result = segment_chunked(store, out, halo=16, client=client)
            assert (tmp_path / "exited-2").exists()
            seg = result.to_segmentation()
            assert np.array_equal(seg.labels, reference.labels)
            assert np.array_equal(seg.border_flags, reference.border_flags)
            assert result.info["chunked"]["resumed_blocks"] >= 3 * 8  # prepare, threshold, distance
            client.wait_for_workers(2, timeout=30)
            pids |= set(client.run(os.getpid).values())
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert len(pids) == 4  # two workers, and the two that replaced the lost ones
    deadline = time.monotonic() + 10
    while any(_running(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_running(p) for p in pids)  # every worker process is gone
