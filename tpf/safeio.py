"""Safe file input and output: atomic writes, whole data sets, locks, bounded reads.

:func:`atomic_write_bytes` writes a temporary file beside the target (fsynced, mode 0666 less the umask) and
renames it over the target; :class:`AtomicDirectory` stages a set of files and installs it whole, under a lock.
A failure raises :class:`~tpf.errors.FileAccessError` naming the file and leaves nothing half-written.
:func:`write_guard` turns SIGTERM into an exception and ignores SIGXFSZ while writing. ``force`` replaces only
regular files. Temporaries carry the writer's pid (``.NAME.PID.XXXXXXXX.tmp``) and are removed by a later write
once that writer is gone. Locks use ``fcntl.flock`` where the platform has it (POSIX); elsewhere (Windows) a
lock is an exclusively created file, which a crashed run can leave behind (the message names it).
"""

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
from contextlib import contextmanager
from pathlib import Path

from .errors import BusyError, FileAccessError, MissingFileError, OverwriteError

try:  # POSIX only; without it, locks are exclusively created files
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["Terminated", "describe_os_error", "write_guard", "check_writable_target", "check_free_space",
           "atomic_write_bytes", "directory_lock", "lock_file", "AtomicDirectory", "read_regular_file", "file_kind",
           "name_max", "remove_stale_temporaries", "FREE_SPACE_MARGIN_BYTES"]

#: Free space that must remain beyond a file written after a free-space check [bytes].
FREE_SPACE_MARGIN_BYTES = 64 * 1024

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
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


# --------------------------------------------------------------------------- names
_O_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_O_NONBLOCK = getattr(os, "O_NONBLOCK", 0)
#: Room left for a target's name inside the names of its temporary files and lock [bytes].
_NAME_ROOM = 180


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


def _temp_prefix(name: str) -> str:
    return f".{_short(name)}.{os.getpid()}."


def _staging_prefix(name: str | None) -> str:
    return f".{_short(name)}.tpf-new-{os.getpid()}-" if name is not None else f".tpf-new-{os.getpid()}-"


def _lock_name(name: str) -> str:
    return f".{_short(name)}.tpf-lock"


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid() or os.name == "nt":  # on Windows os.kill would end the process: never guess there
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True   # it exists (another user's)
    return True


def remove_stale_temporaries(directory: str | os.PathLike, name: str | None, staging: bool = False) -> list[str]:
    """Remove the temporary files (``staging``: directories) of ``name`` whose writer no longer runs (killed by
    SIGKILL) and that are this user's and of the expected kind; returns the names removed."""
    directory = Path(directory)
    if staging:
        pattern = re.compile(re.escape(_staging_prefix(name).rsplit("-", 2)[0]) + r"-([0-9]+)-[a-z0-9_]{8}")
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
        where = directory / entry
        try:
            st = os.lstat(where)
            if euid is not None and st.st_uid != euid:
                continue
            if staging and stat.S_ISDIR(st.st_mode):
                shutil.rmtree(where)
            elif not staging and stat.S_ISREG(st.st_mode):
                os.unlink(where)
            else:
                continue
        except OSError:
            continue
        removed.append(entry)
    return removed


# --------------------------------------------------------------------------- checks
def _may_replace(st: os.stat_result, pst: os.stat_result) -> bool:
    """Whether this process may rename over a file ``st`` in the directory ``pst`` (the sticky bit's rule)."""
    if not pst.st_mode & stat.S_ISVTX or not hasattr(os, "geteuid"):
        return True
    euid = os.geteuid()
    if euid in (st.st_uid, pst.st_uid):
        return True
    try:  # CAP_FOWNER (bit 3 of the effective capabilities) lifts the rule; root without it does not
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> 3 & 1)
    except (OSError, ValueError):
        pass
    return euid == 0


def _probe(directory: Path, name: str, shown: Path) -> None:
    """Create and remove a temporary file as the write will: a read-only or full file system fails here."""
    _unlink_quietly(_write_temp(directory, name, b"", shown))


def _lstat(path: Path) -> os.stat_result | None:
    try:
        return os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise FileAccessError(f"{path}: cannot inspect: {describe_os_error(exc)}") from None


def check_writable_target(path: str | os.PathLike, force: bool = False, make_parents: bool = False,
                          probe: bool = True) -> Path:
    """``path`` as a Path, checked before any work: absent (or, with ``force``, a regular file this process may
    replace, the sticky bit's rule included), a name that fits and does not end in ``/``, in an existing
    (unless ``make_parents``) writable directory (``probe``: a temporary file is made and removed there).

    Raises
    ------
    OverwriteError
        The target exists and ``force`` is not given.
    FileAccessError
        The target is not a regular file, or the directory is not writable.
    MissingFileError
        The directory does not exist.
    """
    raw = os.fspath(path)
    if isinstance(raw, str) and raw.endswith(("/", os.sep)) and raw.strip("/" + os.sep):
        raise FileAccessError(f"{raw}: ends with '/', so it names a directory: give a file name "
                              f"(e.g. {raw}run.rrd)")
    path = Path(path)
    if str(path) in ("", "."):
        raise FileAccessError(f"{str(path)!r}: not a file name")
    parent = path.parent
    pst = _stat_dir(parent)
    limit = name_max(parent) if pst is not None else 255
    if _nbytes(path.name) > limit:
        raise FileAccessError(f"{path}: the name is {_nbytes(path.name)} bytes long, more than the {limit} the "
                              "file system allows")
    st = _lstat(path)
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
    if probe:
        _probe(parent, path.name, path)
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
        free = shutil.disk_usage(path.parent).free   # statvfs's f_bavail * f_frsize on POSIX
    except OSError as exc:
        raise FileAccessError(f"{path}: cannot write: {describe_os_error(exc)}") from None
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
    try:
        fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(name), suffix=".tmp", dir=directory)
    except OSError as exc:
        raise FileAccessError(f"{shown}: cannot write: {describe_os_error(exc)}") from None
    try:
        if hasattr(os, "fchmod"):
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        else:  # pragma: no cover - Windows
            os.chmod(tmp, 0o666 & ~_umask())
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
    """Write ``data`` to ``path`` atomically (a temporary file renamed over it); refuse to replace a file unless
    ``force``. A failure raises :class:`~tpf.errors.FileAccessError` naming ``path`` and changes nothing."""
    path = check_writable_target(path, force=force, make_parents=make_parents)
    if make_parents:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FileAccessError(f"{path}: cannot create its directory: {describe_os_error(exc)}") from None
    remove_stale_temporaries(path.parent, path.name)   # left by a writer killed on the spot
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
def _busy(what: str, lock: Path | None = None) -> BusyError:
    crashed = f" (or one crashed: if no tpf run is writing it, remove {lock})" if lock is not None else ""
    return BusyError(f"{what}: another tpf run is writing it now{crashed}; wait for it to finish")


def _open_own_lock(path: Path, what: str, exclusive: bool) -> int:
    """Open (creating) the lock file ``path``: never through a symbolic link, only our own regular file."""
    def refuse(reason: str) -> FileAccessError:
        return FileAccessError(f"{what}: the lock file {path} {reason}: not tpf's lock file; "
                               "remove it if no tpf run is using it")

    st = _lstat(path)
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
    problem = None
    if not stat.S_ISREG(fst.st_mode):
        problem = f"is {file_kind(fst.st_mode)}"
    elif fst.st_nlink != 1:
        problem = f"has {fst.st_nlink} hard links"
    elif hasattr(os, "geteuid") and fst.st_uid != os.geteuid():
        problem = f"belongs to another user (uid {fst.st_uid})"
    if problem is not None:
        os.close(fd)
        raise refuse(problem)
    return fd


def _release_lock_file(path: Path, fd: int) -> None:
    """Remove the lock file ``path`` if it is still the file ``fd`` holds, then close ``fd``."""
    try:
        if os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino:
            _unlink_quietly(path)
    except OSError:
        pass
    os.close(fd)


@contextmanager
def directory_lock(directory: Path, what: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the existing ``directory``, refusing at once if another holds it (without
    ``fcntl``: the file ``.tpf-lock`` in it, created exclusively)."""
    if fcntl is None:  # pragma: no cover - exercised by a test that hides fcntl
        with lock_file(directory / ".tpf-lock", what):
            yield
        return
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError as exc:
        raise FileAccessError(f"{directory}: cannot open: {describe_os_error(exc)}") from None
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
    """Hold an exclusive ``flock`` on the lock file ``path`` (created, and removed when released).

    Opened with ``O_NOFOLLOW``: a link, FIFO, device, a file with other hard links or another user's is refused
    (:class:`~tpf.errors.FileAccessError`). A run that opened the file just before its holder removed it starts
    again, so two runs never both hold the lock. Without ``fcntl``, the lock is the exclusive creation.
    """
    if fcntl is None:  # pragma: no cover - exercised by a test that hides fcntl
        fd = _open_own_lock(path, what, exclusive=True)
        try:
            yield
        finally:
            _release_lock_file(path, fd)
        return
    for _ in range(100):
        fd = _open_own_lock(path, what, exclusive=False)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise _busy(what) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path, follow_symlinks=False).st_ino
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
        _release_lock_file(path, fd)  # removed while still holding it


class AtomicDirectory:
    """Write a set of files into ``directory`` so that it holds either the old set or the new one, whole.

    As a context manager: write each file (:meth:`write`) into :attr:`staging`, then leave the block; if it
    raises, ``directory`` is untouched. A new ``directory`` is staged beside it and renamed into place; an
    existing one is staged inside it and its files renamed over the old ones with SIGINT and SIGTERM held,
    ``last`` (the file describing the set) removed first and installed last. Only the files in ``names`` are
    replaced, only regular ones, and only with ``force``. A lock refuses a second concurrent writer.
    """

    def __init__(self, directory: str | os.PathLike, names: Iterable[str], force: bool = False,
                 last: str | None = None) -> None:
        if str(directory) == "":
            raise FileAccessError("'': an empty directory name (give a directory, e.g. data/identification)")
        self.directory = Path(directory)
        if self.directory.name in ("", ".", ".."):
            self.directory = Path(os.path.abspath(self.directory))
        self.names = list(names)
        self.force = force
        self.last = last
        self.staging: Path = self.directory  # set on entry
        self._locks: list = []
        self._guard = None
        self._new = False

    def _check(self) -> None:
        d = self.directory
        pst = _stat_dir(d.parent)
        limit = name_max(d.parent) if pst is not None else 255
        if _nbytes(d.name) > limit:
            raise FileAccessError(f"{d}: the name is {_nbytes(d.name)} bytes long, more than the {limit} the "
                                  "file system allows")
        st = _lstat(d)
        if st is None:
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
            lock = (lock_file(self.directory.parent / _lock_name(self.directory.name), str(self.directory))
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
            own = self.directory.name if self._new else None
            remove_stale_temporaries(where, own, staging=True)   # of runs killed on the spot (SIGKILL)
            self.staging = Path(tempfile.mkdtemp(prefix=_staging_prefix(own), dir=where))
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
                check_writable_target(self.directory / name, force=self.force, probe=False)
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
    """The bytes of the regular file ``path`` of at most ``limit_bytes`` (a FIFO is never opened for a blocking
    read; a directory, device or FIFO is named as such; a file over the limit is refused before it is read)."""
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
