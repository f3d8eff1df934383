"""An output folder written as one transaction: all of a run's files appear together, or none do.

A command that writes a folder (``fgnav run``, ``simulate``, ``convert``, ``compare``, ``montecarlo``)
writes into a hidden staging folder beside ``--out`` (``.NAME.staging-PID``) and, when everything is
written, swaps it into place.  So:

- a run that fails (except with an integrity failure, whose outputs are the evidence), is interrupted (SIGINT, SIGTERM) or fills the disk leaves the previous outputs
  exactly as they were, and removes its staging folder;
- a re-run never mixes two runs' files: files of the previous run that the new one does not write
  disappear with the previous folder;
- two runs on one ``--out`` cannot interleave: the second fails at once with :class:`OutputError`
  naming the pid that holds the lock (``fcntl.flock`` on ``.NAME.lock`` beside the folder; the kernel
  releases it when its holder dies, even by SIGKILL);
- what a SIGKILLed run left (a staging folder, or the previous outputs set aside in the middle of the
  swap, ``.NAME.old-PID``) is cleaned, or put back, by the next run on that folder;
- ``--out`` equal to, inside, or containing an input is refused (the swap would delete the input);
- ``--out`` is checked before the work starts: its parent is created, and a marker file is written
  into the staging folder, so an unwritable location fails in a second, not after the solve.

The swap itself is two renames in one directory (``out`` -> ``.NAME.old-PID``, staging -> ``out``),
with SIGINT and SIGTERM held back between them; only a SIGKILL in that window leaves ``out`` missing,
and the next run renames ``.NAME.old-PID`` back.  Only folders fgnav wrote (they hold the marker file
``.fgnav-output``, or an older run's ``summary.json``, ``comparison.json`` or ``montecarlo.json``) or
empty folders are replaced: a folder of the user's own files is refused rather than deleted.

Why hand-written: the guarantees above are about this product's folders (which folder is ours, which
input must not be replaced, what to tell the user); the primitives are the standard library's
(``os.rename``, ``fcntl.flock``, ``shutil.rmtree``).  See docs/exit-codes.md, "The output folder".
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path

from .. import __version__
from ..errors import IntegrityFailure, OutputError

#: written into every output folder; marks a folder that fgnav may replace as a whole
MARKER = ".fgnav-output"
#: files by which an output folder of an fgnav older than the marker is recognised
_LEGACY_OUTPUTS = ("summary.json", "comparison.json", "montecarlo.json")
#: errno values that mean "the output location cannot take the outputs", whatever the file
_OUTPUT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS}

_ADVICE = {
    errno.ENOSPC: "the disk is full: free some space or choose another --out",
    errno.EDQUOT: "the disk quota is exhausted: free some space or choose another --out",
    errno.EFBIG: "a file exceeds the file-size limit (ulimit -f): raise the limit or write less",
    errno.EROFS: "the file system is read-only: choose another --out",
    errno.EACCES: "permission denied: choose a folder you can write, or fix its permissions",
    errno.EPERM: "operation not permitted: choose a folder you can write",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EISDIR: "a folder is where a file was expected",
    errno.ENOENT: "no such file or folder",
}


def advice(exc: OSError) -> str:
    """What an OSError means for the user, in a few words (falls back to the system's text)."""
    return _ADVICE.get(exc.errno, exc.strerror or str(exc))


def output_error(out: Path, exc: OSError) -> OutputError:
    """An :class:`OutputError` for an OSError met while writing the outputs of ``out``."""
    what = f" ({exc.filename})" if exc.filename else ""
    return OutputError(f"--out {out}: cannot write the outputs{what}: {advice(exc)}; the previous outputs are kept")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _resolve(p) -> Path:
    return Path(os.path.abspath(os.path.expanduser(str(p)))).resolve()


def check_not_input(out: Path, inputs) -> None:
    """Refuse ``out`` equal to, inside, or containing one of ``inputs`` (a swap would replace it)."""
    for inp in inputs:
        if inp is None:
            continue
        src = _resolve(inp)
        if out == src or src in out.parents:
            raise OutputError(f"--out {out} is {'the input' if out == src else 'inside the input'} {src}: "
                              "choose an output folder outside the dataset")
        if out in src.parents:
            raise OutputError(f"--out {out} contains the input {src}: replacing it would delete the input; "
                              "choose another output folder")


class FolderLock:
    """An exclusive, non-blocking lock on ``.NAME.lock`` beside an output folder (``fcntl.flock``).

    The lock file holds the holder's pid (for the message of a second run) and is removed on release.
    Removing a lock file races with a process that opened it just before: so after ``flock`` the
    lock is kept only if the path still names the locked file (same inode), else taken again.
    """

    def __init__(self, out: Path):
        self.out = out
        self.path = out.parent / f".{out.name}.lock"
        self.fd = None

    def acquire(self) -> FolderLock:
        for _ in range(50):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                raise OutputError(f"{self.out}: in use by another fgnav run (pid {holder}); wait for it to end "
                                  "or choose another --out") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                self.fd = fd
                return self
            os.close(fd)
        raise OutputError(f"{self.out}: cannot take the lock {self.path} (it keeps being replaced)")

    def release(self) -> None:
        if self.fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        os.close(self.fd)
        self.fd = None


@contextlib.contextmanager
def output_lock(out_dir):
    """Hold the lock of ``out_dir`` (for commands that add files to an existing folder: ``evaluate``)."""
    out = _resolve(out_dir)
    try:
        lock = FolderLock(out).acquire()
    except OSError as exc:
        raise output_error(out, exc) from None
    try:
        yield out
    finally:
        lock.release()


def _owner(p: Path) -> int | None:
    try:
        return int(p.name.rsplit("-", 1)[1])
    except (IndexError, ValueError):
        return None


def clean_stale(out: Path) -> list[str]:
    """Remove the staging folders, and put back the outputs set aside, that dead runs left beside ``out``.

    Call with the lock held.  Returns what was done (for the log).
    """
    done = []
    parent = out.parent
    for old in sorted(parent.glob(f".{out.name}.old-*")):
        pid = _owner(old)
        if pid is None or (pid != os.getpid() and _pid_alive(pid)):
            continue
        if not out.exists():  # killed between the two renames of the swap: the previous outputs go back
            os.rename(old, out)
            done.append(f"restored {out} from {old.name} (run pid {pid} was killed while replacing it)")
        else:
            shutil.rmtree(old, ignore_errors=True)
            done.append(f"removed {old.name} (left by run pid {pid})")
    for stage in sorted(parent.glob(f".{out.name}.staging-*")):
        pid = _owner(stage)
        if pid is None or (pid != os.getpid() and _pid_alive(pid)):  # ours: a dead run's, with our pid reused
            continue
        shutil.rmtree(stage, ignore_errors=True)
        done.append(f"removed {stage.name} (left by run pid {pid})")
    return done


def _check_replaceable(out: Path) -> None:
    if not out.exists() and not out.is_symlink():
        return
    if not out.is_dir():
        raise OutputError(f"--out {out} exists and is not a folder: choose a folder path")
    if out.is_symlink():
        raise OutputError(f"--out {out} is a symbolic link: give the folder it points to, or another path")
    names = {p.name for p in out.iterdir()}
    if names and MARKER not in names and not names & set(_LEGACY_OUTPUTS):
        raise OutputError(f"--out {out} holds files fgnav did not write ({', '.join(sorted(names)[:3])}"
                          f"{', ...' if len(names) > 3 else ''}); fgnav replaces the whole folder, so give a new "
                          "or empty folder, or one an earlier fgnav command wrote")


@contextlib.contextmanager
def _signals_held():
    """Hold SIGINT and SIGTERM back (delivered on exit) while the swap's two renames run."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _swap(stage: Path, out: Path) -> None:
    """Put ``stage`` in place of ``out``; the previous folder is removed (signals held: no half state)."""
    with _signals_held():
        if out.exists():
            old = out.parent / f".{out.name}.old-{os.getpid()}"
            os.rename(out, old)
            os.rename(stage, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(stage, out)


def _discard(stage: Path) -> None:
    """Remove a staging folder (signals held, so that a second Ctrl-C cannot leave half of it)."""
    with _signals_held():
        shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def output_transaction(out_dir, inputs=(), command: str = "run"):
    """Write a command's output folder as one transaction; yields the staging folder to write into.

    Parameters
    ----------
    out_dir : path-like
        The folder the user asked for (``--out``); replaced as a whole on success.
    inputs : iterable of path-like
        The command's inputs (dataset folder, source folder, truth file): ``out_dir`` may be none of
        them, nor inside one, nor contain one.
    command : str
        Recorded in the marker file.

    Raises
    ------
    OutputError
        ``out_dir`` cannot be written, is locked by another run, is an input, is a file or a folder of
        other files; or an output write failed for lack of space or on a read-only file system (the
        OSError's errno decides; it is chained).
    """
    out = _resolve(out_dir)
    check_not_input(out, inputs)
    stage = out.parent / f".{out.name}.staging-{os.getpid()}"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        lock = FolderLock(out).acquire()
    except OSError as exc:
        raise output_error(out, exc) from None
    try:
        try:
            clean_stale(out)
            _check_replaceable(out)
            stage.mkdir()
            (stage / MARKER).write_text(json.dumps({"written_by": f"fgnav {__version__}", "command": command,
                                                    "pid": os.getpid(), "time_unix_s": time.time()}) + "\n")
        except OSError as exc:
            raise output_error(out, exc) from None
        try:
            try:
                yield stage
            except IntegrityFailure:  # a solution was computed: its outputs, status and reasons are written (exit 4)
                _swap(stage, out)
                raise
            _swap(stage, out)
        except OSError as exc:
            if exc.errno in _OUTPUT_ERRNOS or (exc.errno in (errno.EACCES, errno.EPERM) and _inside(exc.filename, stage)):
                raise output_error(out, exc) from exc
            raise
        finally:
            if stage.exists():
                _discard(stage)
    finally:
        lock.release()


def _inside(filename, folder: Path) -> bool:
    if not filename:
        return False
    p = Path(os.path.abspath(str(filename)))
    return p == folder or folder in p.parents
