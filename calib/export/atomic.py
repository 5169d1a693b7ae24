"""Atomic file writes: every output is written to a temporary file in the same folder, then renamed.

``os.replace`` is atomic on POSIX and Windows when source and target share a file system, which is why the
temporary file lives beside the target and never in /tmp. A crash mid-write leaves the old file (or none),
never a truncated one.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from calib.errors import OutputError


def temp_path_beside(path: str | os.PathLike) -> Path:
    """Create an empty temporary file next to ``path`` (same folder, hidden name) and return its path.

    The caller writes into it and then calls :func:`commit_temp`. Raises OutputError when the folder
    cannot be created or written.
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    except OSError as err:
        raise OutputError(f"cannot write in {folder}: {err.strerror}; choose a writable output folder") from err
    os.close(fd)
    return Path(tmp)


def commit_temp(tmp: str | os.PathLike, path: str | os.PathLike) -> Path:
    """Rename a finished temporary file onto ``path`` (atomic). Removes the temporary file on failure."""
    # mkstemp creates files 0600; an output should be readable like any other file (0644). Reading the
    # umask would mean os.umask(), which is process-global and races with other threads.
    try:
        os.chmod(tmp, 0o644)
    except OSError:
        pass
    try:
        os.replace(tmp, path)
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {err.strerror}; choose a writable output path") from err
    return Path(path)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, os.replace).

    Parent folders are created. Returns the final path. Raises OutputError on any OS failure.
    """
    tmp = temp_path_beside(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {err.strerror}; check free disk space and permissions") from err
    return commit_temp(tmp, path)


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; see :func:`atomic_write_bytes`. Newlines are written as given."""
    return atomic_write_bytes(path, text.encode(encoding))
