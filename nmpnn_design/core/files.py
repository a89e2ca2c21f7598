"""Atomic output files: every file the toolbox writes for a user appears whole or not at all.

A file is written under a temporary name in its own folder (``.NAME.XXXX.SUFFIX``: the suffix kept, so that
``savefig`` and ``numpy.savez`` see the format) and renamed onto its name (``os.replace``, atomic on POSIX) only
when the writer returned; a writer that raises (a full disk, Ctrl-C) leaves the previous file, if any, as it was
and removes the temporary one.  Parent folders are created.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator, Union

from . import interrupt

__all__ = ["atomic_path", "write_text"]


@contextlib.contextmanager
def atomic_path(path: Union[str, Path]) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed onto ``path`` when the block ends without an
    exception, removed otherwise."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        interrupt.check()                       # an interrupted command renames nothing into place
        os.chmod(tmp, 0o666 & ~_UMASK)          # what open() would have made (mkstemp makes 0600)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: Union[str, Path], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: The process's umask, read once at import (os.umask can only be read by setting it).
_UMASK = _umask()
