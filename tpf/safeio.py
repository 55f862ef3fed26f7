"""Safe file input and output: atomic writes, whole data sets, locks, bounded reads.

Every file :mod:`tpf` writes goes through :func:`atomic_write_bytes`: the data
go to a temporary file beside the target, are flushed to disk, get the usual
mode (``0666`` less the umask, as any new file) and are then renamed over the
target. A failed write (full disk, file-size limit, missing or unwritable
directory) raises :class:`~tpf.errors.FileAccessError` naming the file and
leaves neither the target changed nor a temporary file behind.

A data set of several files (``generate-data``) is written by
:class:`AtomicDirectory`: into a staging directory first, installed only when
every file is whole, under a lock (:func:`directory_lock`) that refuses a
second concurrent run.

While either runs, :func:`write_guard` turns SIGTERM into an exception (so the
clean-up runs; a plain SIGTERM would kill the process on the spot) and ignores
SIGXFSZ, so exceeding ``ulimit -f`` makes the write fail with ``EFBIG``
instead of killing the process.

``--force`` replaces only regular files: never a directory, a device node, a
FIFO or a symbolic link (nor what it points to).
"""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import BusyError, FileAccessError, MissingFileError, OverwriteError

__all__ = [
    "Terminated",
    "describe_os_error",
    "write_guard",
    "check_writable_target",
    "check_free_space",
    "atomic_write_bytes",
    "directory_lock",
    "lock_file",
    "AtomicDirectory",
    "read_regular_file",
    "file_kind",
    "FREE_SPACE_MARGIN_BYTES",
]

#: Free space that must remain beyond a file written after a free-space check [bytes].
FREE_SPACE_MARGIN_BYTES = 64 * 1024

_ERRNO_TEXT = {
    errno.ENOSPC: "no space left on the device (the disk is full)",
    errno.EDQUOT: "disk quota exceeded",
    errno.EFBIG: "file too large (the file-size limit, ulimit -f, is exceeded)",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.EROFS: "the file system is read-only",
    errno.ENOENT: "no such file or directory",
    errno.ENOTDIR: "a part of the path is not a directory",
    errno.EISDIR: "is a directory",
    errno.EEXIST: "already exists",
    errno.ENOTEMPTY: "the directory is not empty",
    errno.EXDEV: "on another file system",
    errno.EIO: "input/output error",
    errno.ENAMETOOLONG: "the name is too long",
    errno.ELOOP: "too many levels of symbolic links",
    errno.EBUSY: "the device or resource is busy",
    errno.EMFILE: "too many open files",
    errno.ENOMEM: "out of memory",
}


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived while :func:`write_guard` was active (raised so that clean-up runs)."""


def describe_os_error(exc: OSError) -> str:
    """A short plain-language reason for ``exc`` (no ``[Errno N]`` text)."""
    if exc.errno in _ERRNO_TEXT:
        return _ERRNO_TEXT[exc.errno]
    if exc.errno is not None:
        return f"system error {errno.errorcode.get(exc.errno, exc.errno)}"
    return type(exc).__name__


def file_kind(mode: int) -> str:
    """What ``stat`` mode ``mode`` is, in words ("a directory", "a FIFO", ...)."""
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return name
    return "not a regular file"


# --------------------------------------------------------------------------- signals
@contextmanager
def write_guard() -> Iterator[None]:
    """While writing: SIGTERM raises :class:`Terminated`, SIGXFSZ is ignored.

    Only the main thread can set signal handlers; elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum, frame):
        raise Terminated()

    old_term = signal.signal(signal.SIGTERM, on_term)
    old_xfsz = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGXFSZ, old_xfsz)


@contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back for a few renames, so a set is installed whole or not at all."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


# --------------------------------------------------------------------------- checks
def _lstat(path: Path) -> os.stat_result | None:
    try:
        return os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise FileAccessError(f"{path}: cannot inspect: {describe_os_error(exc)}") from None


def check_writable_target(path: str | os.PathLike, force: bool = False, make_parents: bool = False) -> Path:
    """Check, before any work, that ``path`` can be written.

    The target must not exist (or, with ``force``, be a regular file, which
    will be replaced), and its directory must exist (unless ``make_parents``),
    be a directory and be writable.

    Raises
    ------
    OverwriteError
        The target exists and ``force`` is not given.
    FileAccessError
        The target is not a regular file, or the directory is not writable.
    MissingFileError
        The directory does not exist.
    """
    path = Path(path)
    if str(path) in ("", "."):
        raise FileAccessError(f"{str(path)!r}: not a file name")
    st = _lstat(path)
    if st is not None:
        if not stat.S_ISREG(st.st_mode):
            raise FileAccessError(f"{path}: is {file_kind(st.st_mode)}, not a regular file: tpf replaces only "
                                  "its own regular files, even with --force")
        if not force:
            raise OverwriteError(f"{path}: already exists (use --force / force=True to overwrite)")
    parent = path.parent
    pst = _stat_dir(parent)
    if pst is None:
        if make_parents:
            return path
        raise MissingFileError(f"{path}: cannot write: the directory {parent} does not exist")
    if not stat.S_ISDIR(pst.st_mode):
        raise FileAccessError(f"{path}: cannot write: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FileAccessError(f"{path}: cannot write: the directory {parent} is not writable")
    return path


def _stat_dir(path: Path) -> os.stat_result | None:
    try:
        return os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise FileAccessError(f"{path}: cannot inspect: {describe_os_error(exc)}") from None


def check_free_space(path: str | os.PathLike, nbytes: int) -> None:
    """Refuse (before writing) if ``path``'s file system lacks ``nbytes`` plus a margin of free space."""
    path = Path(path)
    try:
        vfs = os.statvfs(path.parent)
    except OSError as exc:
        raise FileAccessError(f"{path}: cannot write: {describe_os_error(exc)}") from None
    free = vfs.f_bavail * vfs.f_frsize
    if free < nbytes + FREE_SPACE_MARGIN_BYTES:
        raise FileAccessError(f"{path}: cannot write: {nbytes:,} bytes needed but only {free:,} free "
                              f"on the device (the disk is full)")


# --------------------------------------------------------------------------- writing
def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write_temp(directory: Path, name: str, data: bytes, shown: Path) -> Path:
    """Write ``data`` to a new temporary file in ``directory`` (mode 0666 less the umask, fsynced)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=directory)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException as exc:
        _unlink_quietly(Path(tmp))
        if isinstance(exc, OSError):
            raise FileAccessError(f"{shown}: cannot write: {describe_os_error(exc)}") from None
        raise
    return Path(tmp)


def _unlink_quietly(path: Path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def _replace_regular(tmp: Path, path: Path, force: bool) -> None:
    """Rename ``tmp`` over ``path``, which must be absent or (with ``force``) a regular file."""
    st = _lstat(path)
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise FileAccessError(f"{path}: is {file_kind(st.st_mode)}, not a regular file: not replaced")
    if st is not None and not force:
        raise OverwriteError(f"{path}: already exists (use --force / force=True to overwrite)")
    os.replace(tmp, path)


def atomic_write_bytes(path: str | os.PathLike, data: bytes, force: bool = False,
                       make_parents: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically; refuse to replace a file unless ``force``.

    The data go to a temporary file in the same directory, which is flushed
    and renamed over the target, so an interrupted or failed write leaves
    the target as it was and no temporary file. A failure raises
    :class:`~tpf.errors.FileAccessError` naming ``path``.
    """
    path = check_writable_target(path, force=force, make_parents=make_parents)
    if make_parents:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FileAccessError(f"{path}: cannot create its directory: {describe_os_error(exc)}") from None
    with write_guard():
        tmp = _write_temp(path.parent, path.name, data, path)
        try:
            _replace_regular(tmp, path, force)
        except OSError as exc:
            if isinstance(exc, (FileAccessError, OverwriteError)):
                raise
            raise FileAccessError(f"{path}: cannot write: {describe_os_error(exc)}") from None
        finally:
            _unlink_quietly(tmp)
    return path


# --------------------------------------------------------------------------- locks and data sets
@contextmanager
def directory_lock(directory: Path, what: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``directory`` (which must exist); refuse at once if another holds it."""
    try:
        fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as exc:
        raise FileAccessError(f"{directory}: cannot open: {describe_os_error(exc)}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise BusyError(f"{what}: another tpf run is writing it now; wait for it to finish") from None
        yield
    finally:
        os.close(fd)  # closing releases the lock


@contextmanager
def lock_file(path: Path, what: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the lock file ``path`` (created, and removed again when released).

    A run that opened the file just before its holder removed it finds,
    once it has the lock, that the name now means another file (or none),
    and starts again; so two runs never both hold "the" lock.
    """
    for _ in range(100):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise FileAccessError(f"{what}: cannot create the lock file {path.name}: {describe_os_error(exc)}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise BusyError(f"{what}: another tpf run is writing it now; wait for it to finish") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    else:  # pragma: no cover - a hundred lost races in a row
        raise BusyError(f"{what}: cannot take the lock {path.name}")
    try:
        yield
    finally:
        _unlink_quietly(path)  # while still holding it
        os.close(fd)


class AtomicDirectory:
    """Write a set of files into ``directory`` so that it holds either the old set or the new one, whole.

    Use as a context manager: write every file into :attr:`staging`, then
    leave the block. If the block raises (a full disk, an interrupt), the
    staging directory is removed and ``directory`` is untouched.

    * If ``directory`` does not exist, the staging directory is its sibling
      and is renamed into place: one atomic step.
    * If it exists, the staging directory is inside it (the same file system,
      even for a mount point); the new files are then renamed over the old
      ones with SIGINT and SIGTERM held back, ``last`` (the file that
      describes the set) removed first and renamed in last.

    Only the files named in ``names`` are ever replaced, and only if they are
    regular files; without ``force`` none of them may exist. Other files in
    the directory are left alone. A lock (:func:`directory_lock` on the
    directory, or, while it does not exist yet, :func:`lock_file` on a
    hidden sibling lock file) refuses a second concurrent writer.
    """

    def __init__(self, directory: str | os.PathLike, names: Iterable[str], force: bool = False,
                 last: str | None = None) -> None:
        if str(directory) == "":
            raise FileAccessError("'': an empty directory name (give a directory, e.g. data/identification)")
        self.directory = Path(directory)
        self.names = list(names)
        self.force = force
        self.last = last
        self.staging: Path = self.directory  # set on entry
        self._locks: list = []
        self._guard = None
        self._new = False

    def _check(self) -> None:
        d = self.directory
        st = _lstat(d)
        if st is None:
            pst = _stat_dir(d.parent)
            if pst is None or not stat.S_ISDIR(pst.st_mode):
                raise MissingFileError(f"{d}: cannot create: the directory {d.parent} does not exist")
            if not os.access(d.parent, os.W_OK | os.X_OK):
                raise FileAccessError(f"{d}: cannot create: the directory {d.parent} is not writable")
            self._new = True
            return
        if stat.S_ISLNK(st.st_mode):
            st = os.stat(d) if os.path.exists(d) else st
        if not stat.S_ISDIR(st.st_mode):
            raise FileAccessError(f"{d}: is {file_kind(st.st_mode)}, not a directory")
        if not os.access(d, os.W_OK | os.X_OK):
            raise FileAccessError(f"{d}: cannot write: the directory is not writable")
        for name in self.names:
            check_writable_target(d / name, force=self.force)
        self._new = False

    def __enter__(self) -> "AtomicDirectory":
        for _ in range(3):
            self._check()
            was_new = self._new
            lock = (lock_file(self.directory.parent / f".{self.directory.name}.tpf-lock", str(self.directory))
                    if was_new else directory_lock(self.directory, str(self.directory)))
            lock.__enter__()
            try:
                self._check()  # again, under the lock: another run may have finished meanwhile
            except BaseException:
                lock.__exit__(None, None, None)
                raise
            if self._new == was_new:
                self._locks.append(lock)
                break
            lock.__exit__(None, None, None)  # the directory appeared (or vanished): lock the right one
        else:
            raise BusyError(f"{self.directory}: keeps appearing and vanishing; is another program writing it?")
        self._guard = write_guard()
        self._guard.__enter__()
        try:
            where = self.directory.parent if self._new else self.directory
            prefix = f".{self.directory.name}.tpf-new-" if self._new else ".tpf-new-"
            self.staging = Path(tempfile.mkdtemp(prefix=prefix, dir=where))
            os.chmod(self.staging, 0o777 & ~_umask())  # mkdtemp makes 0700; a new directory gets the usual mode
        except BaseException as exc:
            self._release()
            if isinstance(exc, OSError) and not isinstance(exc, FileAccessError):
                raise FileAccessError(f"{self.directory}: cannot write: {describe_os_error(exc)}") from None
            raise
        return self

    def _release(self) -> None:
        if self._guard is not None:
            self._guard.__exit__(None, None, None)
            self._guard = None
        while self._locks:
            self._locks.pop().__exit__(None, None, None)

    def write(self, name: str, data: bytes) -> Path:
        """Write one file of the set into the staging directory; returns its final path."""
        target = self.directory / name
        if name not in self.names:
            raise ValueError(f"{name} is not one of this set's files")
        fd = None
        try:
            fd = os.open(self.staging / name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        except OSError as exc:
            raise FileAccessError(f"{target}: cannot write: {describe_os_error(exc)}") from None
        finally:
            if fd is not None:
                os.close(fd)
        return target

    def _install(self) -> None:
        missing = [n for n in self.names if not (self.staging / n).is_file()]
        if missing:
            raise FileAccessError(f"{self.directory}: incomplete set, {missing[0]} was not written")
        with _signals_held():
            if self._new:
                os.rename(self.staging, self.directory)
                return
            for name in self.names:   # again, just before replacing: only our own regular files
                check_writable_target(self.directory / name, force=self.force)
            order = [n for n in self.names if n != self.last] + ([self.last] if self.last else [])
            if self.last is not None and _lstat(self.directory / self.last) is not None:
                os.unlink(self.directory / self.last)  # the set is described again only when whole
            for name in order:
                os.replace(self.staging / name, self.directory / name)
            os.rmdir(self.staging)

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            if exc_type is None:
                try:
                    self._install()
                except OSError as err:
                    if isinstance(err, (FileAccessError, OverwriteError)):
                        raise
                    raise FileAccessError(f"{self.directory}: cannot install the new files: "
                                          f"{describe_os_error(err)}") from None
        finally:
            if self.staging != self.directory and self.staging.exists():
                shutil.rmtree(self.staging, ignore_errors=True)
            self._release()
        return False


# --------------------------------------------------------------------------- reading
def read_regular_file(path: str | os.PathLike, limit_bytes: int, what: str = "file") -> bytes:
    """The bytes of ``path``, which must be a regular file of at most ``limit_bytes``.

    A FIFO is never opened for blocking reads (it would hang); a directory,
    device or FIFO is named as such; a file over the limit is refused before
    it is read.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise MissingFileError(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise FileAccessError(f"{path}: is a directory, not a {what}") from None
    except OSError as exc:
        raise FileAccessError(f"{path}: cannot read: {describe_os_error(exc)}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FileAccessError(f"{path}: is {file_kind(st.st_mode)}, not a {what}")
        if st.st_size > limit_bytes:
            raise FileAccessError(f"{path}: {st.st_size:,} bytes, more than the limit of {limit_bytes:,} "
                                  f"bytes for a {what}")
        chunks, total = [], 0
        while True:
            block = os.read(fd, 1 << 20)
            if not block:
                break
            total += len(block)
            if total > limit_bytes:
                raise FileAccessError(f"{path}: more than the limit of {limit_bytes:,} bytes for a {what}")
            chunks.append(block)
        return b"".join(chunks)
    except OSError as exc:
        if isinstance(exc, FileAccessError):
            raise
        raise FileAccessError(f"{path}: cannot read: {describe_os_error(exc)}") from None
    finally:
        os.close(fd)
