"""Output files and folders: checked before the work that fills them, written whole or not
at all, every file-system failure an :class:`~energyfn.errors.OutputError` naming the path."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import OutputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def oserror(exc: OSError, path) -> OutputError:
    return OutputError(f"cannot write: {exc.strerror or exc}", path=str(path))


def writable_dir(path) -> Path:
    """Create the folder if needed and prove a file can be made in it (before any work)."""
    p = Path(path)
    try:
        if p.exists() and not p.is_dir():
            raise OutputError("exists and is not a folder", path=str(p))
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=p, prefix=".energyfn-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise oserror(exc, p) from None
    return p


def writable_file(path) -> Path:
    """The file's folder exists and takes a new file; the path is not a folder."""
    p = Path(path)
    if len(p.name.encode()) > 255:
        raise OutputError("file name longer than 255 bytes", path=str(p))
    try:
        if p.is_dir():
            raise OutputError("is a folder, not a file", path=str(p))
        parent = p.parent if str(p.parent) else Path(".")
        if not parent.is_dir():
            raise OutputError("its folder does not exist", path=str(p))
        fd, probe = tempfile.mkstemp(dir=parent, prefix=f".{p.name[:40]}.", suffix=".part")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise oserror(exc, p) from None
    return p


def write_atomic(path, write) -> None:
    """``write(fh)`` into a temporary file beside ``path``, then an atomic rename: the file
    is whole or absent."""
    p = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=p.parent if str(p.parent) else ".",
                                   prefix=f".{p.name[:40]}.", suffix=".part")
        with os.fdopen(fd, "w", newline="") as fh:
            write(fh)
        os.chmod(tmp, 0o666 & ~_umask())       # mkstemp makes 0600; a plain open would not
        os.replace(tmp, p)
        tmp = None
    except OSError as exc:
        raise oserror(exc, p) from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path, text: str) -> None:
    write_atomic(path, lambda fh: fh.write(text))
