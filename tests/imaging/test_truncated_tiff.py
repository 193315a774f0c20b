"""A TIFF with fewer bytes than its pages promise is reported as truncated, naming it.

tifffile reads such a file without raising: it stops at the broken page chain (the first page
then looks like "a single 2-D image"), or fails later with a short read. Files are cut at
several places and in several layouts; the whole file still reads.
"""

import numpy as np
import pytest
import tifffile

from imaging.errors import ScanFormatError
from imaging.io import read_volume

DATA = (np.arange(20 * 30 * 40) % 251).astype(np.uint16).reshape(20, 30, 40)
LAYOUTS = {
    "plain": {},  # tifffile: image data contiguous, pages after it
    "imagej": {"imagej": True, "metadata": {"axes": "ZYX"}},
    "zlib": {"compression": "zlib"},  # one strip per page, interleaved with the pages
}


def _last_byte_used(path) -> int:
    """End of the last structure the file's pages refer to (directories, tag values, image data)."""
    with tifffile.TiffFile(path) as tif:
        end = 0
        for page in tif.pages:
            tags = list(page.tags.values())
            end = max(
                end,
                max(t.offset + tif.tiff.tagsize for t in tags) + tif.tiff.offsetsize,
                max(t.valueoffset + t.valuebytecount for t in tags),
                max(o + c for o, c in zip(page.dataoffsets, page.databytecounts)),
            )
    return end


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("keep", [0.1, 0.5, 0.95, "last byte"])
@pytest.mark.parametrize("mmap", [True, False])
def test_a_cut_tiff_is_said_to_be_truncated(tmp_path, layout, keep, mmap):
    whole = tmp_path / "whole.tif"
    tifffile.imwrite(whole, DATA, **LAYOUTS[layout])
    raw = whole.read_bytes()
    assert np.array_equal(read_volume(whole, mmap=mmap).data, DATA)
    n = _last_byte_used(whole) - 1 if keep == "last byte" else int(len(raw) * keep)
    cut = tmp_path / "cut.tif"
    cut.write_bytes(raw[:n])
    with pytest.raises(ScanFormatError) as err:
        read_volume(cut, mmap=mmap)
    message = str(err.value)
    assert message.startswith(f"{cut}: truncated TIFF: ") and "\n" not in message
    assert "2-D" not in message


def test_a_cut_slice_of_a_folder_is_named(tmp_path):
    folder = tmp_path / "stack"
    folder.mkdir()
    for i in range(4):
        tifffile.imwrite(folder / f"s{i}.tif", DATA[i])
    raw = (folder / "s2.tif").read_bytes()
    (folder / "s2.tif").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ScanFormatError, match=r"s2.tif: truncated TIFF slice: page 0 has image data up to byte"):
        read_volume(folder)


def test_a_single_image_is_still_called_one(tmp_path):
    tifffile.imwrite(tmp_path / "one.tif", DATA[0])
    with pytest.raises(ScanFormatError, match="holds a single 2-D image"):
        read_volume(tmp_path / "one.tif")
