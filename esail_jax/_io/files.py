"""Atomic file writes: a result, a checkpoint, a figure or a tuned config appears whole or not at all."""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path


def write_atomically(path: str | os.PathLike, write: Callable[[str], None]) -> Path:
    """Write ``path`` through ``write(tmp)``, a temporary file beside it, then rename it onto ``path``.

    The temporary name ends in ``path``'s own extension, for writers that
    choose the format by it (Pillow, ffmpeg). The file gets the permissions
    of the one it replaces, else those ``open`` would give it (``0o666``
    less the umask), not the temporary file's private ``0o600``. On any
    failure (an exception, an interrupt) the temporary file is removed and
    ``path`` is left as it was. Returns ``path`` as a Path.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=path.absolute().parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, _permissions(path))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def _permissions(path: Path) -> int:
    """The permission bits a file written at ``path`` gets: the existing file's, else ``0o666`` less the umask."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        umask = os.umask(0)  # reading the umask sets it; put it back at once
        os.umask(umask)
        return 0o666 & ~umask


def write_text_atomically(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 ``text`` at ``path`` atomically (:func:`write_atomically`)."""
    return write_atomically(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
