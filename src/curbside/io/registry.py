"""Format registry: the format comes from the file extension, or is named explicitly.

Format modules are imported only when a file of theirs is opened, so the CLI starts fast
and a missing optional reader never breaks the others.
"""
from __future__ import annotations

import contextlib
import errno
import importlib
import logging
import os
import re
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from ..errors import CurbsideError, InputFileError, OutputError

# format name -> (module, extensions). Longest extension wins (".copc.laz" before ".laz").
_FORMATS: dict[str, tuple[str, tuple[str, ...]]] = {
    "copc": ("curbside.io.copc", (".copc.laz",)),
    "las": ("curbside.io.las", (".las", ".laz")),
    "ply": ("curbside.io.ply", (".ply",)),
    "pcd": ("curbside.io.pcd", (".pcd",)),
    "e57": ("curbside.io.e57", (".e57",)),
    "xyz": ("curbside.io.text", (".xyz", ".txt", ".csv", ".pts")),
    "kitti": ("curbside.io.kitti", (".bin",)),
    "pcap": ("curbside.io.pcap", (".pcap",)),
    "rosbag": ("curbside.io.rosbag", (".bag", ".db3", ".mcap")),
}


log = logging.getLogger(__name__)

# formats whose files carry a CRS record (the rest get a warning when a CRS would be lost)
_HOLDS_CRS = ("las", "copc")


@dataclass(frozen=True)
class Format:
    """What a format module declares as ``FORMAT``: a reader, optionally a writer and a chunked reader."""

    name: str
    read: Callable
    write: Callable | None = None
    iter_chunks: Callable | None = None


def format_names() -> list[str]:
    """The names of the point formats curbside reads or writes."""
    return list(_FORMATS)


def detect_format(path, format: str | None = None) -> str:
    """The format name of ``path``: ``format`` when given (checked), else from its suffix; an InputFileError naming the known formats otherwise."""
    if format is not None:
        if format not in _FORMATS:
            raise InputFileError(f"unknown format {format!r}; known formats: {', '.join(_FORMATS)}")
        return format
    if Path(path).is_dir() and (Path(path) / "metadata.yaml").exists():
        return "rosbag"  # a ROS 2 bag is a folder with metadata.yaml beside its .db3/.mcap files
    name = Path(path).name.lower()
    best = None
    for fmt, (_, exts) in _FORMATS.items():
        for ext in exts:
            if name.endswith(ext) and (best is None or len(ext) > best[1]):
                best = (fmt, len(ext))
    if best is None:
        known = ", ".join(e for _, exts in _FORMATS.values() for e in exts)
        raise InputFileError(f"{path}: unknown file extension; known: {known} (or name the format explicitly)")
    return best[0]


def get_format(path, format: str | None = None) -> Format:
    """The :class:`Format` (reader, writer, chunk iterator) for ``path``, its module imported on first use."""
    fmt = detect_format(path, format)
    module = importlib.import_module(_FORMATS[fmt][0])
    return module.FORMAT


def check_readable(path) -> Path:
    """Raise a one-line error for a missing, non-regular or empty input file."""
    p = Path(path)
    if not p.exists():
        raise InputFileError(f"{p}: no such file")
    if p.is_dir() and (p / "metadata.yaml").exists():
        return p  # ROS 2 bag folder
    if p.is_dir():
        raise InputFileError(f"{p}: is a folder, expected a point-cloud file")
    if p.stat().st_size == 0:
        raise InputFileError(f"{p}: file is empty (0 bytes)")
    return p


def check_writable(path, inputs=()) -> Path:
    """Raise a one-line error when ``path`` cannot become a file or is one of ``inputs``.

    Commands call this before long work so a bad output path fails at once, not after it. The
    folder is not made here (a run that fails must leave no new folders behind): the writer makes
    it, inside the run's :func:`output_transaction` where one is open.
    """
    path = Path(path)
    for src in inputs:
        if _same_file(Path(src), path):
            raise InputFileError(f"{path}: output is the input file; curbside never overwrites its input, pick another name")
    if path.is_dir():
        raise InputFileError(f"{path}: is a folder; give a file name for the output")
    check_folder_writable(path.parent, path)
    return path


def check_folder_writable(folder, target=None) -> Path:
    """Raise a one-line error when ``folder`` cannot be made or written into (a file in the way,
    a read-only file system, no permission); ``target`` is the output named in the message."""
    folder = Path(folder)
    target = Path(target) if target is not None else folder
    for up in (folder, *folder.parents):
        if up.exists():
            if not up.is_dir():
                raise InputFileError(f"{target}: cannot write there ({up} is a file, not a folder)")
            if _read_only(up):
                raise OutputError(f"{target}: cannot write there ({up} is on a read-only file system); choose another folder")
            if not os.access(up, os.W_OK | os.X_OK):
                raise OutputError(f"{target}: cannot write there (no permission to write into {up}); choose another folder")
            break
    return folder


def _read_only(folder: Path) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except (OSError, AttributeError):
        return False


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and a.samefile(b))
    except OSError:
        return False


def visible_files(folder, suffixes) -> list[Path]:
    """The files of ``folder`` whose suffix (lower case) is in ``suffixes``, by name; hidden ones
    (a run's temporary files among them) left out. Callers say themselves what an empty list means."""
    return sorted(p for p in Path(folder).iterdir()
                  if p.suffix.lower() in suffixes and not p.name.startswith(".") and p.is_file())


def read(path, format: str | None = None, **kwargs):
    """Read a whole point cloud into a :class:`~curbside.cloud.Cloud`."""
    fmt = get_format(path, format)
    check_readable(path)
    cloud = fmt.read(Path(path), **kwargs)
    cloud.meta.setdefault("source", str(path))
    return cloud


def write(cloud, path, format: str | None = None, **kwargs) -> Path:
    """Write a cloud; the file appears complete or not at all (temporary file, then rename)."""
    fmt = get_format(path, format)
    if fmt.write is None:
        raise InputFileError(f"{path}: curbside reads {fmt.name} but does not write it; pick another extension")
    if cloud.crs is not None and fmt.name not in _HOLDS_CRS:
        log.warning("%s: %s files cannot hold a CRS; %s is not written (use .las/.laz/.copc.laz to keep it)",
                    path, fmt.name, cloud.crs.name)
    from ..errors import CurbsideError

    with atomic_output(path) as tmp:
        try:
            fmt.write(cloud, tmp, **kwargs)
        except CurbsideError as exc:
            # The writer names the file it was handed, the temporary one; the user named ``path``.
            text = str(exc)
            if str(tmp) in text:
                raise type(exc)(text.replace(str(tmp), str(path))) from None
            raise
    return Path(path)


def iter_chunks(path, n_points: int = 1_000_000, format: str | None = None, **kwargs) -> Iterator:
    """Yield Clouds of at most ``n_points`` points; bounded memory where the format allows it."""
    if n_points <= 0:
        from ..errors import ParameterError

        raise ParameterError(f"n_points must be positive; got {n_points}")
    fmt = get_format(path, format)
    check_readable(path)
    if fmt.iter_chunks is not None:
        yield from fmt.iter_chunks(Path(path), n_points, **kwargs)
        return
    cloud = fmt.read(Path(path), **kwargs)
    for start in range(0, len(cloud), n_points):
        yield cloud.subset(slice(start, start + n_points))


def output_name(path) -> Path:
    """The file a temporary path of :func:`atomic_output` becomes (``.a.x1y2.tmp.laz`` -> ``a.laz``),
    for messages a writer logs while it writes; any other path as it is."""
    import re

    path = Path(path)
    m = re.match(r"^\.(?P<stem>.+)\.[A-Za-z0-9_]+\.tmp(?P<suffix>\..+)$", path.name)
    return path.with_name(m["stem"] + m["suffix"]) if m else path


# Temporary names carry the writer's process id (``.a.p1234_x1y2.tmp.laz``), so a later run can tell
# the leftovers of a killed run (its process is gone) from the files of a run still writing.
_LEFTOVER = re.compile(r"^\..+\.p(?P<pid>\d+)_[A-Za-z0-9_]+\.tmp(\..*)?$")
_SPILL_LEFTOVER = re.compile(r"^\.copc-spill-p(?P<pid>\d+)_[A-Za-z0-9_]+$")


def temp_prefix(stem: str) -> str:
    """The prefix of a temporary file or folder for ``stem`` written by this process."""
    return f".{stem}.p{os.getpid()}_"


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # someone else's live process
    return True


def clean_leftovers(folder) -> list[Path]:
    """Remove the temporary files and COPC spill folders a killed curbside run left in ``folder``
    (their process is gone), with a warning naming them; return what was removed."""
    import shutil

    folder = Path(folder)
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        m = _LEFTOVER.match(entry.name) or _SPILL_LEFTOVER.match(entry.name)
        if m is None or _pid_alive(int(m["pid"])):
            continue
        path = Path(entry.path)
        with contextlib.suppress(OSError):
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(path)
            else:
                path.unlink()
            removed.append(path)
    if removed:
        log.warning("%s: removed %d leftover(s) of an earlier run that was killed (%s)", folder, len(removed),
                    ", ".join(p.name for p in removed[:3]) + (" ..." if len(removed) > 3 else ""))
    return removed


def _write_error(exc: BaseException, path) -> OutputError | None:
    """The one-line error for a failed write of ``path``: no space, read-only, no permission. lazrs
    wraps the OSError of a full disk in its own error, so the chain and the text are both read."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        code = getattr(exc, "errno", None)
        text = str(exc)
        if code in (errno.ENOSPC, errno.EDQUOT) or "No space left on device" in text or "Disk quota exceeded" in text:
            return OutputError(f"no space left on device writing {path}: free space or choose another folder")
        if code == errno.EROFS or "Read-only file system" in text:
            return OutputError(f"cannot write {path}: read-only file system; choose another folder")
        if code in (errno.EACCES, errno.EPERM) and isinstance(exc, OSError):
            return OutputError(f"cannot write {path}: permission denied; choose another folder")
        exc = exc.__cause__ or exc.__context__
    return None


def _probe_write(tmp: Path, path) -> OutputError | None:
    """Why a writer failed where its error does not say: lazrs reports a full disk as "Failed to call
    seek" and numpy's tofile as "N requested and 0 written", both without the errno. Writing a few
    pages more to the temporary file (removed anyway) asks the file system itself."""
    try:
        with open(tmp, "ab") as fh:
            fh.write(b"\0" * 65536)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as exc:
        return _write_error(exc, path)
    return None


class _Transaction:
    """The files one command run writes: on failure they are removed (a replaced file gets its old
    contents back) together with the folders the run made, so a failed run leaves nothing behind."""

    def __init__(self, files=(), folders=()):
        self.created: list[Path] = []     # final paths that did not exist before this run
        self.backups: dict[Path, Path] = {}  # final path -> hard link to its old contents
        self.new_dirs: list[Path] = []    # folders (and their missing parents) the outputs need
        self.dir_snapshots: dict[Path, set[str]] = {}
        for path in files:
            self._note_missing(Path(path).parent)
        for folder in folders:
            folder = Path(folder)
            if folder.is_dir():
                self.dir_snapshots[folder] = {d for d, _, _ in os.walk(folder)}
            self._note_missing(folder)

    def _note_missing(self, folder: Path) -> None:
        for up in (folder, *folder.parents):
            if up.exists() or up in self.new_dirs:
                break
            self.new_dirs.append(up)

    def replacing(self, path: Path) -> None:
        """Called before a temporary file is renamed onto ``path``."""
        if path in self.backups or path in self.created:
            return
        if not path.exists():
            self.created.append(path)
            return
        backup = Path(tempfile.mktemp(prefix=temp_prefix(path.name), suffix=".tmp.bak", dir=path.parent))
        try:
            os.link(path, backup)
        except OSError:
            return  # no hard links here: the old file cannot be kept, the new one simply replaces it
        self.backups[path] = backup

    def commit(self) -> None:
        """Keep the new outputs: drop the backups of the files they replaced."""
        for backup in self.backups.values():
            with contextlib.suppress(OSError):
                backup.unlink()

    def rollback(self) -> None:
        """Undo the outputs: remove what was created and put every replaced file back."""
        import shutil

        for path in reversed(self.created):
            with contextlib.suppress(OSError):
                path.unlink()
        for path, backup in self.backups.items():
            with contextlib.suppress(OSError):
                os.replace(backup, path)
        for root, before in self.dir_snapshots.items():
            for d, _, _ in sorted(os.walk(root), key=lambda w: -len(w[0])):
                if d not in before:
                    with contextlib.suppress(OSError):
                        os.rmdir(d)
        for d in self.new_dirs:  # deepest first: they were collected from the output upwards
            if d.is_dir():
                shutil.rmtree(d, ignore_errors=True)


_TRANSACTIONS: list[_Transaction] = []


@contextlib.contextmanager
def output_transaction(files=(), folders=()):
    """All outputs of one run appear whole or not at all: inside it, a failure (an error, Ctrl-C,
    SIGTERM) removes what the run wrote, restores the files it replaced and removes the folders it
    made for its output ``files`` and ``folders``. Leftovers of killed runs in those folders are
    cleaned first."""
    for path in files:
        clean_leftovers(Path(path).parent)
    for folder in folders:
        clean_leftovers(folder)
    transaction = _Transaction(files, folders)
    _TRANSACTIONS.append(transaction)
    try:
        yield transaction
    except BaseException:
        transaction.rollback()
        raise
    else:
        transaction.commit()
    finally:
        _TRANSACTIONS.remove(transaction)


@contextlib.contextmanager
def folder_lock(folder):
    """Hold ``folder/.curbside.lock`` for one run: a second run into the same folder is refused at
    once (two runs would mix their frames); the lock goes with the process, even when it is killed."""
    import fcntl

    folder = Path(folder)
    path = folder / ".curbside.lock"
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise _write_error(exc, path) or OutputError(f"{folder}: cannot lock the folder ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise OutputError(f"{folder}: another curbside run (process {holder}) is writing into this folder; "
                              "wait for it to finish or choose another folder") from None
        try:  # the file may have been removed by the run that held it, between open and lock
            if os.fstat(fd).st_ino == os.stat(path).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)
    with contextlib.suppress(OSError):  # the process id only names the holder; a full disk must not stop the run here
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
    try:
        yield path
    finally:
        with contextlib.suppress(OSError):
            path.unlink()
        os.close(fd)


@contextlib.contextmanager
def output_folder(folder):
    """Fill ``folder`` as one run's output: every file written into it appears or none does
    (:func:`output_transaction`), the folder is made if it is missing, and :func:`folder_lock` keeps
    a second run out of it. Yields the folder as a Path."""
    folder = Path(folder)
    with output_transaction(folders=[folder]):
        folder.mkdir(parents=True, exist_ok=True)
        with folder_lock(folder):
            yield folder


def _make_folder(folder: Path, target: Path) -> None:
    check_folder_writable(folder, target)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _write_error(exc, target) or InputFileError(f"{target}: cannot create its folder ({exc.strerror})") from None


def publish(tmp, path) -> Path:
    """Rename a finished temporary file (one written under a :func:`temp_prefix` name in the same
    folder) onto ``path``, as :func:`atomic_output` does: the running output transaction learns of
    ``path``, so a failed run still removes it (or restores the file it replaced)."""
    path = Path(path)
    if _TRANSACTIONS:
        _TRANSACTIONS[-1].replacing(path)
    try:
        os.replace(tmp, path)
    except OSError as exc:
        raise _write_error(exc, path) or InputFileError(f"{path}: cannot write there ({exc.strerror})") from None
    return path


@contextlib.contextmanager
def atomic_output(path):
    """Yield a temporary path beside ``path`` (same suffix); rename it onto ``path`` on success.

    Keeps the suffix so writers that pick compression by extension still work. A full disk, a
    read-only folder or missing permission becomes a one-line :class:`OutputError`; the temporary
    file never outlives a failure (an error, Ctrl-C, SIGTERM).
    """
    path = check_writable(path)
    _make_folder(path.parent, path)
    suffix = "".join(path.suffixes[-2:]) if path.name.lower().endswith(".copc.laz") else path.suffix
    try:
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path.stem), suffix=".tmp" + suffix, dir=path.parent)
    except OSError as exc:
        raise _write_error(exc, path) or InputFileError(f"{path}: cannot write there ({exc.strerror})") from None
    os.close(fd)
    tmp = Path(tmp)
    try:
        try:
            yield tmp
        except Exception as exc:
            error = _write_error(exc, path)
            if error is None and not isinstance(exc, CurbsideError):
                error = _probe_write(tmp, path)
            if error is not None:
                raise error from None
            raise
        # mkstemp creates 0600 files; give the output the permissions a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        if tmp.exists():
            os.chmod(tmp, 0o666 & ~umask)
        publish(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
