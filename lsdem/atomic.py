"""Atomic file output: write to a temporary file beside the target, rename it over the target
only once it is complete. An interrupted write leaves any previous file intact and no partial file
under the target's name.

:func:`atomic_path` is the one place where an output file meets the disk: a full disk (ENOSPC), a
file over the file system's or the process's size limit (EFBIG), an exhausted quota (EDQUOT), a
folder that cannot be written or a folder in the way all end in :class:`lsdem.errors.OutputError`
naming the target, with the temporary file removed and an earlier file of that name unchanged.
The complete file is flushed to the disk (``fsync``) before it is renamed.

HDF5 files go through :func:`atomic_hdf5`, because the HDF5 library does not survive a failed
write: the error comes back, but the file it leaves open cannot be closed (closing it raises
again, and the process crashes when the object is freed). :func:`atomic_hdf5` never lets the
HDF5 library write to the disk itself: a file written at once is built in memory and its bytes
written with plain I/O; a file written frame by frame (a trajectory) streams through a file
object that takes the disk's refusal in HDF5's place.
"""

from __future__ import annotations

import errno as _errno
import io
import os
import tempfile
import uuid
from contextlib import contextmanager, suppress
from pathlib import Path

from .errors import LsdemError, OutputError

#: errno values that mean "no room for this file": the disk, a quota or a size limit.
NO_ROOM = {
    _errno.ENOSPC: "the disk is full",
    _errno.EDQUOT: "the disk quota is exhausted",
    _errno.EFBIG: "the file is larger than the file system or the process allows",
}

#: Bytes written per ``os.write`` call.
_BLOCK = 1 << 24
#: Largest expected size (bytes) of an HDF5 file that :func:`atomic_hdf5` builds in memory; a
#: larger one streams (its ``size_hint``).
IN_MEMORY_LIMIT = 1 << 30


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _short_write_errno(tmp) -> int | None:
    """Why a write to ``tmp`` stopped short when the writer said only that (tifffile, for one):
    the errno of writing one byte more at its end, which the disk refuses for the same reason
    (the file is discarded)."""
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_APPEND)
    except OSError:
        return None
    try:
        os.write(fd, b"\0")
        os.fsync(fd)
    except OSError as exc:
        return exc.errno
    finally:
        os.close(fd)
    return None


def _output_error(path: Path, exc: OSError, existed: bool, tmp=None) -> OutputError:
    """The :class:`OutputError` of a failed write of ``path`` (to the temporary file ``tmp``)."""
    code = exc.errno if exc.errno is not None or tmp is None else _short_write_errno(tmp)
    why = NO_ROOM.get(code)
    blocking = next((p for p in path.parents if p.exists()), None) if code in (_errno.EEXIST, _errno.ENOTDIR) else None
    if why:
        reason = f"{why} ({exc.strerror or os.strerror(code)})"
    elif blocking is not None and not blocking.is_dir():
        reason = f"{blocking} is a file, not a folder"
    else:
        reason = exc.strerror or f"the write failed ({exc})"
    kept = f"the earlier {path.name} is kept unchanged" if existed else "nothing was written under this name"
    err = OutputError(f"{path}: cannot write it: {reason}; {kept}")
    err.errno = code
    return err


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (not possible everywhere: then skipped)."""
    with suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextmanager
def atomic_path(path):
    """Yield a temporary path in the target's folder; on success rename it to ``path``.

    The file gets the permissions an ordinary ``open(path, "w")`` would give (0666 less umask),
    and is flushed to the disk before the rename.

    Raises
    ------
    OutputError
        The folder cannot be made or written, ``path`` is a folder, or the body ran out of room
        (ENOSPC, EDQUOT, EFBIG) while writing the temporary file; the temporary file is removed
        and an earlier file at ``path`` is left as it was. Other exceptions of the body pass
        through unchanged (the temporary file is removed as well).
    """
    path = Path(path)
    existed = path.is_file()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise _output_error(path, exc, existed) from None
    os.close(fd)
    try:
        yield Path(tmp)
        try:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.chmod(tmp, 0o666 & ~_umask())
            os.replace(tmp, path)
        except OSError as exc:
            raise _output_error(path, exc, existed) from None
        _fsync_folder(path.parent)
    except OSError as exc:
        # a write of the temporary file failed: no room (errno), or a writer that tells no errno
        writing = exc.errno in NO_ROOM or exc.filename is None or str(exc.filename) == tmp
        if isinstance(exc, LsdemError) or not writing:
            Path(tmp).unlink(missing_ok=True)
            raise
        err = _output_error(path, exc, existed, tmp)
        Path(tmp).unlink(missing_ok=True)
        raise err from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_writable(path) -> Path:
    """``path`` if a file can be written under its name, else :class:`OutputError` naming it: its
    folder can be made and written, and ``path`` is not a folder. For a check before the work
    that makes the file (the write itself can still fail: a full disk). Makes the folder."""
    path = Path(path)
    existed = path.is_file()
    if path.is_dir():
        raise OutputError(f"{path}: cannot write it: it is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise _output_error(path, exc, existed) from None
    os.close(fd)
    os.unlink(probe)
    return path


def write_bytes(path, data) -> None:
    """Write ``data`` to the (new, empty) file ``path`` with plain I/O and flush it to the disk.

    Raises OSError as the operating system does (an ENOSPC or EFBIG under :func:`atomic_path`
    becomes its :class:`OutputError`).
    """
    view = memoryview(data).cast("B")
    fd = os.open(path, os.O_WRONLY | os.O_TRUNC)
    try:
        done = 0
        while done < len(view):
            done += os.write(fd, view[done : done + _BLOCK])
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_hdf5(path, stream: bool = False, size_hint: int = 0):
    """An HDF5 file open for writing, moved to ``path`` atomically when the block ends.

    Parameters
    ----------
    path : str or Path
        The target. Nothing appears under this name until the file is complete; an error in
        the block (or a full disk) leaves an earlier file of that name unchanged.
    stream : bool
        False (default): the file is built in memory (HDF5's ``core`` driver, no backing
        store) and, when the block ends, its image is written with plain Python I/O to a
        temporary file beside ``path``, flushed to the disk and renamed. The HDF5 library never
        writes to the disk, so a full disk is an ordinary ``OSError`` in Python, never a failed
        HDF5 close. **Memory:** the whole file is held in memory, and once more while its image
        is taken, so the peak is the data being written plus about twice the file's size: right
        for files written at once (libraries, labels, checkpoints), wrong for a file that grows
        over a run.
        True: for a file written frame by frame over a run (a trajectory), whose size is not
        bounded by anything in memory. The HDF5 file streams to the temporary file through
        a Python file object (h5py's ``fileobj`` driver) that never reports a failed write to
        HDF5: when the disk refuses a write, the object keeps that write and every later one in
        memory, so that HDF5 sees a consistent file and closes cleanly, and the file refuses
        further use (any ``file[name]`` raises :class:`OutputError`), so a writer stops within
        one frame and the memory kept stays about one frame. Memory: HDF5's caches only.
    size_hint : int
        Bytes of data the file will hold, where known: above :data:`IN_MEMORY_LIMIT` the file
        streams (as with ``stream=True``) instead of doubling that much memory.

    Yields
    ------
    h5py.File

    Raises
    ------
    OutputError
        No room for the file (disk full, quota, size limit), or its folder cannot be written:
        the message names ``path``; no temporary file is left.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        if stream or size_hint > IN_MEMORY_LIMIT:
            with _streamed_hdf5(path, tmp) as f:
                yield f
            return
        import h5py

        # a name of its own: HDF5 would take a second open file of the same name for the first
        f = h5py.File(f"{path}.{uuid.uuid4().hex}.image", "w", driver="core", backing_store=False)
        try:
            yield f
            f.flush()
            image = f.id.get_file_image()
        finally:
            f.close()
        write_bytes(tmp, image)


@contextmanager
def _streamed_hdf5(path: Path, tmp: Path):
    import h5py

    raw = _RefusalTolerantFile(tmp)

    class _Streamed(h5py.File):
        def __getitem__(self, name):
            if raw.error is not None:
                raise _output_error(path, raw.error, path.is_file())
            return super().__getitem__(name)

    try:
        f = _Streamed(raw, "w")
    except BaseException:
        raw.close(sync=False)
        raise
    try:
        yield f
    except BaseException:
        with suppress(Exception):
            f.close()
        with suppress(OSError):
            raw.close(sync=False)
        raise
    f.close()
    if raw.error is not None:
        raw.close(sync=False)
        raise _output_error(path, raw.error, path.is_file())
    raw.close()


class _RefusalTolerantFile(io.RawIOBase):
    """A read-write file for h5py's ``fileobj`` driver that takes the disk's refusal of a write
    in HDF5's place.

    Until a write fails it is the file at ``path``. The first failed write (or extending
    truncate) is kept in :attr:`error`; from then on the failed write and every later one are
    kept in memory, laid over the file's content for reads, so that HDF5 sees the file it wrote
    and closes cleanly. :meth:`close` flushes the file to the disk (``sync``); an HDF5 file still
    open then (a writer that was never closed) is served from memory, never from a closed file.
    """

    def __init__(self, path):
        super().__init__()
        self._fd = None
        self._fd = os.open(path, os.O_RDWR)
        self._pos = 0
        self._size = 0  # the size HDF5 sees
        self._overlay: list[tuple[int, bytes]] = []  # writes kept in memory after the refusal
        self.error: OSError | None = None

    def readable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        base = {os.SEEK_SET: 0, os.SEEK_CUR: self._pos, os.SEEK_END: self._size}[whence]
        self._pos = base + offset
        return self._pos

    def readinto(self, buffer) -> int:
        view = memoryview(buffer).cast("B")
        n = max(0, min(len(view), self._size - self._pos))
        got = os.preadv(self._fd, [view[:n]], self._pos) if n and self._fd is not None else 0
        view[got:n] = bytes(n - got)  # past what reached the disk: zeros, or the overlay below
        for start, data in self._overlay:
            lo, hi = max(start, self._pos), min(start + len(data), self._pos + n)
            if lo < hi:
                view[lo - self._pos : hi - self._pos] = data[lo - start : hi - start]
        self._pos += n
        return n

    def write(self, buffer) -> int:
        view = memoryview(buffer).cast("B")
        n, done = len(view), 0
        if self.error is None and self._fd is not None:
            try:
                while done < n:
                    done += os.pwrite(self._fd, view[done:], self._pos + done)
            except OSError as exc:
                self.error = exc
        if done < n:
            self._overlay.append((self._pos + done, bytes(view[done:])))
        self._pos += n
        self._size = max(self._size, self._pos)
        return n

    def truncate(self, size: int | None = None) -> int:
        size = self._pos if size is None else size
        if self.error is None and self._fd is not None:
            try:
                os.ftruncate(self._fd, size)
            except OSError as exc:
                self.error = exc
        self._size = size
        return size

    def flush(self) -> None:
        pass

    def close(self, sync: bool = True) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            if sync and self.error is None:
                os.fsync(fd)
        finally:
            os.close(fd)
            super().close()
