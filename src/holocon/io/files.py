"""Output files: checked before any work, replaced atomically, and never left half-written or as a temporary.

`output_problem` / `check_output` say, before anything is computed, why a path cannot be written (its folder is
missing or not a folder, the path is a folder, the folder or the existing file is not writable). `replacing` is
the one way holocon writes a file: a temporary beside the target, renamed onto it when the block succeeds and
removed when it fails, including on KeyboardInterrupt and SystemExit, which the command line raises for SIGINT
and SIGTERM (holocon.cli.app) so that a signal removes the temporary too.
"""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

from holocon.errors import HoloconError, UsageError
from holocon.escape import one_line

TEMPORARY_MARK = ".tmp"  # every temporary's name holds it; `.{name}.XXXX.tmp{suffix}` for outputs
PROBE_PREFIX = ".holocon-probe-"
# errno values that mean the disk, not the code, failed a write inside a replacing block
_WRITE_FAILURES = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO, errno.EROFS, errno.EACCES, errno.EPERM}


class OutputError(HoloconError):
    """An output file could not be written (exit status 1)."""


def _shown(path: Path | str) -> str:
    """A path for a message: on one line, control characters visible (a file name may hold escape sequences)."""
    return one_line(str(path))


def _folder_problem(folder: Path) -> tuple[str, str] | None:
    """Why files cannot be created in `folder` (message, hint), or None."""
    try:
        status = os.stat(folder)
    except (FileNotFoundError, NotADirectoryError):
        # The nearest ancestor that exists says which it is: a folder missing, or a file where a folder should be.
        for ancestor in folder.parents:
            try:
                if not stat.S_ISDIR(os.stat(ancestor).st_mode):
                    return f"'{_shown(ancestor)}' is a file, not a folder", "choose a path inside an existing folder"
                break
            except (FileNotFoundError, NotADirectoryError):
                continue
            except OSError:
                break
        return f"the folder '{_shown(folder)}' does not exist", "create it first, or choose another folder"
    except OSError as error:
        return f"the folder '{_shown(folder)}' cannot be used ({error.strerror})", "choose another folder"
    if not stat.S_ISDIR(status.st_mode):
        return f"'{_shown(folder)}' is a file, not a folder", "choose a path inside an existing folder"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"the folder '{_shown(folder)}' is not writable (permission denied)", "choose another folder"
    # access() says yes to root whatever the mode; a read-only or immutable folder (or /proc) only shows when a
    # file is really created there, as the atomic write will do.
    try:
        handle, name = tempfile.mkstemp(dir=folder, prefix=PROBE_PREFIX)
    except OSError as error:
        return f"the folder '{_shown(folder)}' is not writable ({error.strerror})", "choose another folder"
    try:
        os.close(handle)
    finally:
        os.unlink(name)
    return None


def output_problem(path: Path) -> tuple[str, str] | None:
    """Why `path` cannot be written as an output file, as (message, hint), or None when it can.

    Checked without writing the file: its folder exists, is a folder and takes new files; the path is not a
    folder; an existing file is writable (as a plain open() would need). Devices and pipes are written in place.
    """
    path = Path(path)
    if os.path.islink(path):
        path = Path(os.path.realpath(path))  # the file a symbolic link names is the one replaced
    try:
        status = os.stat(path)
    except OSError:
        status = None  # missing, or a folder on the way is not one: the folder check says which
    if status is not None:
        if stat.S_ISDIR(status.st_mode):
            return f"'{_shown(path)}' is a folder, not a file", "give the name of a file, for example inside that folder"
        if not os.access(path, os.W_OK):
            return f"'{_shown(path)}' exists and is not writable", "change its permissions, or choose another name"
        if not stat.S_ISREG(status.st_mode):
            return None  # /dev/null, a terminal, a pipe: written in place, as there is nothing to replace
    return _folder_problem(path.parent)


def check_output(path: Path) -> None:
    """Raise UsageError (naming the path, not an option) when `path` cannot be written as an output file."""
    problem = output_problem(path)
    if problem is not None:
        raise UsageError(*problem)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back (delivered on leaving) while a temporary is created and recorded."""
    usable = hasattr(signal, "pthread_sigmask") and threading.current_thread() is threading.main_thread()
    if not usable:
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _is_write_failure(error: OSError, names: tuple[str, ...]) -> bool:
    """Whether an OSError from inside a replacing block is the write failing (not other work done in the block)."""
    return error.filename in names or (error.filename is None and error.errno in _WRITE_FAILURES)


@contextlib.contextmanager
def replacing(path: Path, *, private: bool = False, prefix: str | None = None) -> Iterator[Path]:
    """A temporary file beside `path` to write; renamed onto `path` when the block succeeds, removed when it fails.

    The file gets the mode a plain open() would give it (a new file 0666 less the umask, an existing one keeps
    its mode), or stays 0600 (mkstemp's) when `private`. The temporary's name ends in the target's suffix, for
    writers that choose a format by it (matplotlib, ffmpeg); a private one (a cache entry) ends in `.tmp`.
    A symbolic link is kept: the file it names is replaced. A device or pipe (/dev/null) is written in place.
    Failures to write a public output raise OutputError naming it; a private file's failures stay OSError.
    """
    path = Path(path)
    target = Path(os.path.realpath(path))
    try:
        existing = os.stat(target)
    except OSError:
        existing = None
    if existing is not None and not stat.S_ISREG(existing.st_mode) and not stat.S_ISDIR(existing.st_mode):
        yield path  # nothing to replace: renaming over /dev/null would replace the device itself
        return
    suffix = TEMPORARY_MARK if private else TEMPORARY_MARK + target.suffix
    temporary: Path | None = None
    try:
        try:
            # Held so that a signal cannot land between creating the file and recording its name (a leak).
            with _signals_held():
                handle, name = tempfile.mkstemp(dir=target.parent, prefix=prefix or f".{target.name}.", suffix=suffix)
                temporary = Path(name)
            os.close(handle)
            yield temporary
            if not private:
                if existing is not None:
                    os.chmod(temporary, stat.S_IMODE(existing.st_mode))
                    if (existing.st_uid, existing.st_gid) != (os.getuid(), os.getgid()):
                        with contextlib.suppress(OSError):  # only root may give the file back to its owner
                            os.chown(temporary, existing.st_uid, existing.st_gid)
                else:
                    umask = os.umask(0)
                    os.umask(umask)
                    os.chmod(temporary, 0o666 & ~umask)
            os.replace(temporary, target)
        except OSError as error:
            names = (str(temporary), str(target), str(path), str(target.parent))
            if private or not (temporary is None or _is_write_failure(error, names)):
                raise
            reason = error.strerror or str(error)
            raise OutputError(f"cannot write '{_shown(path)}': {reason}", "check the folder and the free space") from None
    except BaseException:
        if temporary is not None:
            temporary.unlink(missing_ok=True)
        raise


def temporaries(folder: Path) -> list[Path]:
    """The temporary files `replacing` (or the output check) left in `folder`: none, unless a process was killed."""
    return sorted(p for p in folder.iterdir() if p.name.startswith(".") and (TEMPORARY_MARK in p.name or p.name.startswith(PROBE_PREFIX)))
