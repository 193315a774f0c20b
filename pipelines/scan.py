"""Reading a scan for the pipelines, with the voxel-size policy.

Where the file carries no voxel size and none is given, the pipelines assume
:data:`DEFAULT_VOXEL_SIZE` (10 micrometres, a typical laboratory micro-CT voxel for sand) and say
so: lengths, masses and times of the simulation then scale with that assumption (a grain of
20 voxels is taken to be 0.2 mm across).
"""

from __future__ import annotations

import numpy as np

import imaging

#: Voxel size (m) assumed when neither the file nor the user gives one.
DEFAULT_VOXEL_SIZE = 1e-5


def load_scan(path, voxel_size: float | None = None, crop=None):
    """Read a scan; returns ``(volume, note)`` with ``note`` saying where the voxel size came from.

    Parameters
    ----------
    path : str or Path
        Any format :func:`imaging.read_volume` reads.
    voxel_size : float, optional
        Voxel size in metres (cubic voxels); takes precedence over the file's.
    crop : sequence of 3 (start, stop) pairs, optional
        Region of interest (z, y, x) in voxels, see :func:`imaging.preprocess.crop`.

    Returns
    -------
    volume : imaging.Volume
        Spacing in metres; ``meta["spacing_source"]`` is "argument", "file" or "assumed".
    note : str
    """
    volume = imaging.read_volume(path, spacing=voxel_size)
    source = volume.meta.get("spacing_source")
    if source == "default":
        volume = volume.replace(
            spacing=DEFAULT_VOXEL_SIZE, meta={**volume.meta, "units": "m", "spacing_source": "assumed"}
        )
        refused = volume.meta.get("spacing_refused")
        gives = "gives no voxel size" if refused is None else f"gives a voxel size that was refused ({refused})"
        note = f"the file {gives} and none was given (--voxel-size): assuming {DEFAULT_VOXEL_SIZE * 1e6:g} um"
    elif source == "argument":
        note = f"voxel size {voxel_size * 1e6:g} um as given"
    else:
        note = f"voxel size {np.asarray(volume.spacing) * 1e6} um read from the file"
    if crop is not None:
        volume = imaging.preprocess.crop(volume, crop)
    return volume, note


def parse_crop(text: str | None):
    """``"z0:z1,y0:y1,x0:x1"`` to ``((z0, z1), (y0, y1), (x0, x1))``; None stays None."""
    from .errors import PipelineError

    if text is None:
        return None
    try:
        parts = [p.split(":") for p in text.split(",")]
        out = tuple((int(a), int(b)) for a, b in parts)
    except ValueError:
        out = ()
    if len(out) != 3:
        raise PipelineError(f"--crop {text!r}: expected z0:z1,y0:y1,x0:x1 in voxels")
    return out
