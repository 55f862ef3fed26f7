"""Safe file I/O: atomic writes (a fsynced temporary renamed over the target), whole data sets under a lock
(:class:`AtomicDirectory`), ``flock`` locks (else exclusively created files), bounded reads. ``force`` replaces
only regular files; every failure is a :class:`~tpf.errors.TPFError` naming the file, nothing half-written."""

from __future__ import annotations

import errno
import hashlib
import os
import re
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from .errors import BusyError, FileAccessError, MissingFileError, OverwriteError, TPFError

try:  # POSIX only; without it, locks are exclusively created files
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["Terminated", "describe_os_error", "write_guard", "check_writable_target", "check_free_space",
           "atomic_write_bytes", "directory_lock", "lock_file", "AtomicDirectory", "read_regular_file", "file_kind",
           "name_max", "remove_stale_temporaries", "FREE_SPACE_MARGIN_BYTES"]

#: Free space that must remain beyond a file written after a free-space check [bytes].
FREE_SPACE_MARGIN_BYTES = 64 * 1024
#: Room left for a target's name inside the names of its temporary files and lock [bytes].
_NAME_ROOM = 180
_O_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_O_NONBLOCK = getattr(os, "O_NONBLOCK", 0)

_ERRNO_TEXT = {
    errno.ENOSPC: "no space left on the device (the disk is full)", errno.EDQUOT: "disk quota exceeded",
    errno.EFBIG: "file too large (the file-size limit, ulimit -f, is exceeded)", errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted", errno.EROFS: "the file system is read-only",
    errno.ENOENT: "no such file or directory", errno.ENOTDIR: "a part of the path is not a directory",
    errno.EISDIR: "is a directory", errno.EEXIST: "already exists", errno.ENOTEMPTY: "the directory is not empty",
    errno.EXDEV: "on another file system", errno.EIO: "input/output error", errno.ENAMETOOLONG: "the name is too long",
    errno.ELOOP: "too many levels of symbolic links", errno.EBUSY: "the device or resource is busy",
    errno.EMFILE: "too many open files", errno.ENOMEM: "out of memory",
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


@contextmanager
def _access_errors(what: str) -> Iterator[None]:
    """Turn an ``OSError`` that is not a :class:`~tpf.errors.TPFError` into ``FileAccessError("what: reason")``."""
    try:
        yield
    except OSError as exc:
        if isinstance(exc, TPFError):
            raise
        raise FileAccessError(f"{what}: {describe_os_error(exc)}") from None


def file_kind(mode: int) -> str:
    """What ``stat`` mode ``mode`` is, in words ("a directory", "a FIFO", ...)."""
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return name
    return "not a regular file"


@contextmanager
def write_guard() -> Iterator[None]:
    """While writing: SIGTERM raises :class:`Terminated`, SIGXFSZ is ignored (in the main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum, frame):
        raise Terminated()

    old_term = signal.signal(signal.SIGTERM, on_term)
    xfsz = getattr(signal, "SIGXFSZ", None)   # POSIX only
    old_xfsz = signal.signal(xfsz, signal.SIG_IGN) if xfsz is not None else None
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        if xfsz is not None:
            signal.signal(xfsz, old_xfsz)


@contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back for a few renames, so a set is installed whole or not at all."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def name_max(directory: str | os.PathLike) -> int:
    """The longest file name ``directory``'s file system allows [bytes] (255 where it cannot be asked)."""
    try:
        return int(os.pathconf(directory, "PC_NAME_MAX"))
    except (AttributeError, OSError, ValueError):
        return 255


def _nbytes(name: str) -> int:
    return len(os.fsencode(name))


def _short(name: str, room: int = _NAME_ROOM) -> str:
    """``name`` if it fits in ``room`` bytes, else its start, ``~`` and a hash of the whole name."""
    if _nbytes(name) <= room:
        return name
    digest = hashlib.sha256(os.fsencode(name)).hexdigest()[:12]
    keep = name
    while _nbytes(keep) + 1 + len(digest) > room:
        keep = keep[:-1]
    return f"{keep}~{digest}"


def _staging_stem(name: str | None) -> str:
    return f".{_short(name)}.tpf-new" if name is not None else ".tpf-new"


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid() or os.name == "nt":  # on Windows os.kill would end the process: never guess there
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        pass   # it exists (another user's)
    return True


def remove_stale_temporaries(directory: str | os.PathLike, name: str | None, staging: bool = False) -> list[str]:
    """Remove the temporary files (``staging``: directories) of ``name`` whose writer no longer runs, if they are
    this user's and of the expected kind; returns the names removed."""
    directory = Path(directory)
    if staging:
        pattern = re.compile(re.escape(_staging_stem(name)) + r"-([0-9]+)-[a-z0-9_]{8}")
    else:
        pattern = re.compile(re.escape(f".{_short(name)}.") + r"([0-9]+)\.[a-z0-9_]{8}\.tmp")
    euid = os.geteuid() if hasattr(os, "geteuid") else None
    removed = []
    try:
        entries = os.listdir(directory)
    except OSError:
        return removed
    for entry in entries:
        m = pattern.fullmatch(entry)
        if m is None or _pid_alive(int(m.group(1))):
            continue
        with suppress(OSError):
            st = os.lstat(directory / entry)
            if (euid is None or st.st_uid == euid) and (stat.S_ISDIR if staging else stat.S_ISREG)(st.st_mode):
                (shutil.rmtree if staging else os.unlink)(directory / entry)
                removed.append(entry)
    return removed


def _stat(path: Path, follow: bool = False) -> os.stat_result | None:
    """``lstat`` (``follow``: ``stat``) of ``path``; ``None`` if absent (``follow``: or under a non-directory)."""
    try:
        return os.stat(path, follow_symlinks=follow)
    except OSError as exc:
        if isinstance(exc, FileNotFoundError) or (follow and isinstance(exc, NotADirectoryError)):
            return None
        raise FileAccessError(f"{path}: cannot inspect: {describe_os_error(exc)}") from None


def _check_name(path: Path, pst: os.stat_result | None) -> None:
    """Refuse a name longer than the file system of ``path.parent`` (stat ``pst``, ``None``: absent) allows."""
    limit = name_max(path.parent) if pst is not None else 255
    if _nbytes(path.name) > limit:
        raise FileAccessError(f"{path}: the name is {_nbytes(path.name)} bytes long, more than the {limit} the "
                              "file system allows")


def _may_replace(st: os.stat_result, pst: os.stat_result) -> bool:
    """Whether this process may rename over a file ``st`` in the directory ``pst`` (the sticky bit's rule)."""
    if not pst.st_mode & stat.S_ISVTX or not hasattr(os, "geteuid"):
        return True
    euid = os.geteuid()
    if euid in (st.st_uid, pst.st_uid):
        return True
    with suppress(OSError, ValueError):  # CAP_FOWNER (bit 3 of CapEff) lifts the rule; root without it does not
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> 3 & 1)
    return euid == 0


def check_writable_target(path: str | os.PathLike, force: bool = False, make_parents: bool = False,
                          probe: bool = True) -> Path:
    """``path`` as a Path, checked before any work: absent (or, with ``force``, a regular file this process may
    replace), a name that fits, in an existing (unless ``make_parents``) writable directory (``probe``: a
    temporary file is made there). Raises OverwriteError (exists, no ``force``), FileAccessError (not a regular
    file, directory not writable), MissingFileError (no directory)."""
    raw = os.fspath(path)
    if isinstance(raw, str) and raw.endswith(("/", os.sep)) and raw.strip("/" + os.sep):
        raise FileAccessError(f"{raw}: ends with '/', so it names a directory: give a file name "
                              f"(e.g. {raw}run.rrd)")
    path = Path(path)
    if str(path) in ("", "."):
        raise FileAccessError(f"{str(path)!r}: not a file name")
    parent = path.parent
    pst = _stat(parent, follow=True)
    _check_name(path, pst)
    st = _stat(path)
    if st is not None:
        if not stat.S_ISREG(st.st_mode):
            raise FileAccessError(f"{path}: is {file_kind(st.st_mode)}, not a regular file: tpf replaces only "
                                  "its own regular files, even with --force")
        if not force:
            raise OverwriteError(f"{path}: already exists (use --force / force=True to overwrite)")
        if pst is not None and not _may_replace(st, pst):
            raise FileAccessError(f"{path}: cannot replace it: it belongs to another user and the directory "
                                  f"{parent} is sticky (only the file's owner may replace it)")
    if pst is None:
        if make_parents:
            return path
        raise MissingFileError(f"{path}: cannot write: the directory {parent} does not exist")
    if not stat.S_ISDIR(pst.st_mode):
        raise FileAccessError(f"{path}: cannot write: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FileAccessError(f"{path}: cannot write: the directory {parent} is not writable")
    if probe:  # a temporary file made and removed as the write will: a read-only or full file system fails here
        _unlink_quietly(_write_temp(parent, path.name, b"", path))
    return path


def check_free_space(path: str | os.PathLike, nbytes: int) -> None:
    """Refuse (before writing) if ``path``'s file system lacks ``nbytes`` plus a margin of free space."""
    path = Path(path)
    with _access_errors(f"{path}: cannot write"):
        free = shutil.disk_usage(path.parent).free   # statvfs's f_bavail * f_frsize on POSIX
    if free < nbytes + FREE_SPACE_MARGIN_BYTES:
        raise FileAccessError(f"{path}: cannot write: {nbytes:,} bytes needed but only {free:,} free "
                              f"on the device (the disk is full)")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write_fd(fd: int, data: bytes) -> None:
    """Write ``data`` to ``fd``, fsync and close it."""
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _unlink_quietly(path: Path) -> None:
    with suppress(FileNotFoundError):
        os.unlink(path)


def _write_temp(directory: Path, name: str, data: bytes, shown: Path) -> Path:
    """Write ``data`` to a new temporary file of ``name`` in ``directory`` (mode 0666 less the umask, fsynced)."""
    with _access_errors(f"{shown}: cannot write"):
        fd, tmp = tempfile.mkstemp(prefix=f".{_short(name)}.{os.getpid()}.", suffix=".tmp", dir=directory)
    try:
        with _access_errors(f"{shown}: cannot write"):
            if hasattr(os, "fchmod"):
                os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
            else:  # pragma: no cover - Windows
                os.chmod(tmp, 0o666 & ~_umask())
            _write_fd(fd, data)
    except BaseException:
        _unlink_quietly(Path(tmp))
        raise
    return Path(tmp)


def atomic_write_bytes(path: str | os.PathLike, data: bytes, force: bool = False, make_parents: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically; replace a file only with ``force``. Raises as
    :func:`check_writable_target`; a failed write changes nothing."""
    path = check_writable_target(path, force=force, make_parents=make_parents)
    if make_parents:
        with _access_errors(f"{path}: cannot create its directory"):
            path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent, path.name)   # left by a writer killed on the spot
    with write_guard():
        tmp = _write_temp(path.parent, path.name, data, path)
        try:
            with _access_errors(f"{path}: cannot write"):
                st = _stat(path)   # again, just before the rename
                if st is not None and not stat.S_ISREG(st.st_mode):
                    raise FileAccessError(f"{path}: is {file_kind(st.st_mode)}, not a regular file: not replaced")
                if st is not None and not force:
                    raise OverwriteError(f"{path}: already exists (use --force / force=True to overwrite)")
                os.replace(tmp, path)
        finally:
            _unlink_quietly(tmp)
    return path


def _busy(what: str, lock: Path | None = None) -> BusyError:
    crashed = f" (or one crashed: if no tpf run is writing it, remove {lock})" if lock is not None else ""
    return BusyError(f"{what}: another tpf run is writing it now{crashed}; wait for it to finish")


def _same_file(path: Path, fd: int) -> bool:
    try:
        return os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
    except OSError:
        return False


def _open_own_lock(path: Path, what: str, exclusive: bool) -> int:
    """Open (creating) the lock file ``path``: never through a symbolic link, only our own regular file."""
    def refuse(reason: str) -> FileAccessError:
        return FileAccessError(f"{what}: the lock file {path} {reason}: not tpf's lock file; "
                               "remove it if no tpf run is using it")

    st = _stat(path)
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise refuse(f"is {file_kind(st.st_mode)}")
    flags = os.O_RDWR | os.O_CREAT | _O_NOFOLLOW | _O_NONBLOCK | (os.O_EXCL if exclusive else 0)
    try:
        fd = os.open(path, flags, 0o666)
    except FileExistsError:
        raise _busy(what, path) from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise refuse("is a symbolic link") from None
        raise FileAccessError(f"{what}: cannot create the lock file {path.name}: {describe_os_error(exc)}") from None
    fst = os.fstat(fd)
    problem = (f"is {file_kind(fst.st_mode)}" if not stat.S_ISREG(fst.st_mode)
               else f"has {fst.st_nlink} hard links" if fst.st_nlink != 1
               else f"belongs to another user (uid {fst.st_uid})"
               if hasattr(os, "geteuid") and fst.st_uid != os.geteuid()
               else None)
    if problem is not None:
        os.close(fd)
        raise refuse(problem)
    return fd


@contextmanager
def directory_lock(directory: Path, what: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the existing ``directory``, refusing at once if another holds it (without
    ``fcntl``: the file ``.tpf-lock`` in it, created exclusively)."""
    if fcntl is None:  # pragma: no cover - exercised by a test that hides fcntl
        with lock_file(directory / ".tpf-lock", what):
            yield
        return
    with _access_errors(f"{directory}: cannot open"):
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise _busy(what) from None
        yield
    finally:
        os.close(fd)  # closing releases the lock


@contextmanager
def lock_file(path: Path, what: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the lock file ``path`` (created, removed when released; a link, FIFO,
    device, hard-linked or foreign file is refused; a file removed under us is opened again)."""
    for _ in range(100):
        fd = _open_own_lock(path, what, exclusive=fcntl is None)
        if fcntl is None:  # pragma: no cover - exercised by a test that hides fcntl
            break
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise _busy(what) from None
        if _same_file(path, fd):
            break
        os.close(fd)
    else:  # pragma: no cover - a hundred lost races in a row
        raise BusyError(f"{what}: cannot take the lock {path.name}")
    try:
        yield
    finally:  # removed while still holding it, if it is still ours
        if _same_file(path, fd):
            _unlink_quietly(path)
        os.close(fd)


class AtomicDirectory:
    """Write a set of files into ``directory`` so that it holds the old set or the new one, whole: :meth:`write`
    each into :attr:`staging` inside the ``with`` block (an exception leaves ``directory`` untouched); they are
    renamed into place with SIGINT/SIGTERM held, ``last`` removed first and installed last; only ``names``, only
    regular files, only with ``force``; a lock refuses a second writer."""

    def __init__(self, directory: str | os.PathLike, names: Iterable[str], force: bool = False,
                 last: str | None = None) -> None:
        if str(directory) == "":
            raise FileAccessError("'': an empty directory name (give a directory, e.g. data/identification)")
        self.directory = Path(directory)
        if self.directory.name in ("", ".", ".."):
            self.directory = Path(os.path.abspath(self.directory))
        self.names, self.force = list(names), force
        self.last = last
        self.staging: Path = self.directory  # set on entry
        self._locks: list = []
        self._guard, self._new = None, False

    def _check(self) -> None:
        d = self.directory
        pst = _stat(d.parent, follow=True)
        _check_name(d, pst)
        st = _stat(d)
        self._new = st is None
        if st is None:
            if pst is None or not stat.S_ISDIR(pst.st_mode):
                raise MissingFileError(f"{d}: cannot create: the directory {d.parent} does not exist")
            if not os.access(d.parent, os.W_OK | os.X_OK):
                raise FileAccessError(f"{d}: cannot create: the directory {d.parent} is not writable")
            return
        if stat.S_ISLNK(st.st_mode):
            st = os.stat(d) if os.path.exists(d) else st
        if not stat.S_ISDIR(st.st_mode):
            raise FileAccessError(f"{d}: is {file_kind(st.st_mode)}, not a directory")
        if not os.access(d, os.W_OK | os.X_OK):
            raise FileAccessError(f"{d}: cannot write: the directory is not writable")
        for name in self.names:
            check_writable_target(d / name, force=self.force)

    def __enter__(self) -> "AtomicDirectory":
        d = self.directory
        for _ in range(3):
            self._check()
            was_new = self._new
            lock = lock_file(d.parent / f".{_short(d.name)}.tpf-lock", str(d)) if was_new else directory_lock(d, str(d))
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
            raise BusyError(f"{d}: keeps appearing and vanishing; is another program writing it?")
        self._guard = write_guard()
        self._guard.__enter__()
        try:
            with _access_errors(f"{d}: cannot write"):
                where, own = (d.parent, d.name) if self._new else (d, None)
                remove_stale_temporaries(where, own, staging=True)   # of runs killed on the spot (SIGKILL)
                self.staging = Path(tempfile.mkdtemp(prefix=f"{_staging_stem(own)}-{os.getpid()}-", dir=where))
                os.chmod(self.staging, 0o777 & ~_umask())  # mkdtemp makes 0700; a new directory gets the usual mode
        except BaseException:
            self._release()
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
        if name not in self.names:
            raise ValueError(f"{name} is not one of this set's files")
        target = self.directory / name
        with _access_errors(f"{target}: cannot write"):
            _write_fd(os.open(self.staging / name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), data)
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
                check_writable_target(self.directory / name, force=self.force, probe=False)
            order = [n for n in self.names if n != self.last] + ([self.last] if self.last else [])
            if self.last is not None and _stat(self.directory / self.last) is not None:
                os.unlink(self.directory / self.last)  # the set is described again only when whole
            for name in order:
                os.replace(self.staging / name, self.directory / name)
            os.rmdir(self.staging)

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            if exc_type is None:
                with _access_errors(f"{self.directory}: cannot install the new files"):
                    self._install()
        finally:
            if self.staging != self.directory and self.staging.exists():
                shutil.rmtree(self.staging, ignore_errors=True)
            self._release()
        return False


def read_regular_file(path: str | os.PathLike, limit_bytes: int, what: str = "file") -> bytes:
    """The bytes of the regular file ``path`` of at most ``limit_bytes``: a FIFO is never opened for a blocking
    read, a directory, device or FIFO is named as such, a file over the limit is refused before it is read."""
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
        with _access_errors(f"{path}: cannot read"):
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise FileAccessError(f"{path}: is {file_kind(st.st_mode)}, not a {what}")
            if st.st_size > limit_bytes:
                raise FileAccessError(f"{path}: {st.st_size:,} bytes, more than the limit of {limit_bytes:,} "
                                      f"bytes for a {what}")
            chunks, total = [], 0
            while block := os.read(fd, 1 << 20):
                total += len(block)
                if total > limit_bytes:
                    raise FileAccessError(f"{path}: more than the limit of {limit_bytes:,} bytes for a {what}")
                chunks.append(block)
            return b"".join(chunks)
    finally:
        os.close(fd)
