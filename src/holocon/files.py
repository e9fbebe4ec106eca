"""Files replaced atomically: readers see the old file or the whole new one, and a failure leaves nothing."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def replacing(path: Path, *, private: bool = False, prefix: str | None = None) -> Iterator[Path]:
    """A temporary file beside `path` to write; renamed onto `path` when the block succeeds, removed when it fails.

    The file gets the mode a plain open() would give it, or stays 0600 (mkstemp's) when `private`.
    """
    handle, name = tempfile.mkstemp(dir=path.resolve().parent, prefix=prefix or f".{path.name}.", suffix=".tmp")
    os.close(handle)
    temporary = Path(name)
    try:
        yield temporary
        if not private:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
