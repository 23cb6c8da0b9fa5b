"""Files written whole or not at all, by any number of processes at once."""

from __future__ import annotations

import os
import shutil
import socket
from collections.abc import Callable
from pathlib import Path


def write_atomically(path: str | os.PathLike[str], write: Callable[[Path], object]) -> None:
    """Let ``write`` fill a partial file beside ``path``, then move it onto ``path`` in one step.

    A reader sees the old file or the new one, never a truncated one, and a crash leaves ``path`` as it was.
    Each process writes a partial file of its own (host and process id in its name): processes that write
    the same file at once (two study runs sharing a folder, two environments spinning up one uncached
    baseline, on one machine or a cluster's shared storage) would otherwise move each other's partial file
    away. The last to finish wins.

    :param path: the file to write.
    :param write: writes the whole content to the path it is given.
    """
    path = Path(path)
    partial = path.with_name(f".{path.name}.{socket.gethostname()}.{os.getpid()}.partial")
    try:
        write(partial)
        os.replace(partial, path)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise


def write_text_atomically(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all (see :func:`write_atomically`)."""
    write_atomically(path, lambda partial: partial.write_text(text))


def copy_atomically(source: str | os.PathLike[str], destination: str | os.PathLike[str]) -> None:
    """Copy ``source`` onto ``destination`` whole or not at all (see :func:`write_atomically`)."""
    write_atomically(destination, lambda partial: shutil.copyfile(source, partial))
