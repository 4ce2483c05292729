"""Files labcli writes: refused before any work when they cannot be written, and never
overwritten unless the user said ``--force``."""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from labcli.errors import UsageError


def check_output(
    path: str | Path,
    option: str,
    force: bool = False,
    folder: bool = False,
    make_parents: bool = False,
) -> Path:
    """Refuse an output the user cannot have: an existing file (without ``force``), a
    folder that does not exist or cannot be written.

    Parameters
    ----------
    path
        The file (or with ``folder``, the folder) to be written.
    option
        The option that named it, for the message (e.g. ``--out``).
    force
        Overwriting an existing file is allowed.
    folder
        ``path`` is a folder that will hold new files (created if missing).
    make_parents
        The file's missing folders will be created.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    if folder:
        if path.exists() and not path.is_dir():
            raise UsageError(f"{option}: {path} is a file, not a folder")
        parent = path if path.is_dir() else _existing_parent(path)
    else:
        check_name_length(path, option)
        if path.is_dir():
            raise UsageError(f"{option}: {path} is a folder; give a file name")
        if os.path.lexists(path) and not force:
            raise UsageError(
                f"{option}: {path} exists; give another name, or --force to overwrite it"
            )
        check_replaceable(path, option)
        parent = path.parent if str(path.parent) else Path(".")
        if make_parents:
            parent = _existing_parent(parent)
            if parent != path.parent and not parent.is_dir():
                raise UsageError(f"{option}: cannot create the folder of {path}")
        elif not parent.is_dir():
            raise UsageError(f"{option}: the folder {parent} of {path} does not exist")
    probe_writable(parent, option, path)
    return path


def check_distinct(
    outputs: Sequence[tuple[str, str | Path | None]],
    inputs: Sequence[tuple[str, str | Path | None]] = (),
) -> None:
    """The one rule between what a command reads and what it writes: no output may be
    one of the command's inputs, nor another of its outputs. Files are compared as the
    operating system resolves them (a link, ``./``, ``..`` and a second hard link name
    the file they lead to), so no spelling gets around it. ``--force`` does not lift it:
    it replaces a file the user names, never the one the command is reading.

    Parameters
    ----------
    outputs
        ``(option, path)`` of each file the command would write; ``None`` paths are
        skipped.
    inputs
        ``(what, path)`` of each file it reads (the runs, ``--params``, ``--validate``...).

    Raises
    ------
    UsageError
        Naming the output's option, the file and what else it is.
    """
    read = [(what, Path(p), file_identity(p)) for what, p in inputs if p is not None]
    written: list[tuple[str, Path, tuple[object, ...]]] = []
    for option, path in outputs:
        if path is None:
            continue
        key = file_identity(path)
        for what, source, other in read:
            if key == other:
                raise UsageError(
                    f"{option}: {path} is {_also(what, source, path)}, which this command "
                    "reads; labcli never writes over its own input, not even with --force: "
                    "give another name"
                )
        for what, other_path, other in written:
            if key == other:
                raise UsageError(
                    f"{option}: {path} is also {_also(what, other_path, path)}; each output "
                    "needs a file of its own: give another name"
                )
        written.append((option, Path(path), key))


def _also(what: str, source: Path, path: str | Path) -> str:
    named = "" if str(source) == str(path) else f" {source}"
    return f"{what}{named}" if what.startswith("--") else f"the input {what}{named}"


def file_identity(path: str | Path) -> tuple[object, ...]:
    """What a name resolves to: an existing file's device and inode (links followed),
    else its absolute resolved path."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return ("path", os.path.realpath(path))
    return ("file", st.st_dev, st.st_ino)


def _existing_parent(path: Path) -> Path:
    for parent in (path, *path.parents):
        if parent.is_dir():
            return parent
    return Path(".")


def check_name_length(path: Path, option: str) -> None:
    """Refuse a file name longer than the file system takes (255 bytes on most), before
    any work, rather than an ``OSError`` once the work is done."""
    folder = _existing_parent(path.parent if str(path.parent) else Path("."))
    try:
        limit = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        limit = 255
    size = len(os.fsencode(path.name))
    if size > limit:
        raise UsageError(
            f"{option}: the name {path.name[:40]}... is {size} bytes long; this file system "
            f"takes names of at most {limit} bytes: give a shorter name"
        )


def probe_writable(folder: Path, option: str, path: Path) -> None:
    """Refuse ``path`` if nothing can be created in ``folder`` (read-only, no permission,
    a read-only file system)."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".labcli-probe-", dir=folder)
    except OSError as exc:
        raise UsageError(
            f"{option}: cannot write {path}: {exc.strerror or exc} ({folder})"
        ) from None
    os.close(fd)
    os.unlink(probe)


_KINDS = (
    (stat.S_ISLNK, "a symbolic link"),
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def check_replaceable(path: str | Path, option: str = "--out") -> None:
    """Refuse a name ``--force`` may not replace: anything but a regular file (a symbolic
    link, a folder, a FIFO, a device, a socket: labcli never removes one), or a run file
    another process is writing (it holds HDF5's exclusive lock). A name that does not
    exist, or a regular file nobody writes, passes."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise UsageError(f"{option}: cannot look at {path}: {exc.strerror or exc}") from None
    for test, kind in _KINDS:
        if test(mode):
            raise UsageError(
                f"{option}: {path} is {kind}, not a regular file; labcli writes and replaces "
                "regular files only: give a file name"
            )
    if being_written(path):
        raise UsageError(
            f"{option}: {path} is being written by another run; give another name, or wait "
            "for that run to end"
        )


def being_written(path: str | Path) -> bool:
    """True if another process holds ``path`` open for writing through HDF5 (its
    exclusive lock); readers (a shared lock) do not count."""
    import fcntl

    if os.path.abspath(path) in _HELD:
        return False  # this process holds it (:func:`hold`): its own run replaces it
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)


def temporary_beside(path: str | Path) -> Path:
    """A new empty file beside ``path`` (``.<stem>-XXXX<suffix>``, so that a figure's
    format still follows the name), readable as a file the user creates would be."""
    path = Path(path)
    # the temporary name must fit the file system too: a long stem is cut (``.`` + stem
    # + ``-`` + mkstemp's 8 characters + the suffix within 255 bytes)
    room = 255 - 10 - len(os.fsencode(path.suffix))
    stem = os.fsencode(path.stem)[: max(room, 1)].decode("utf-8", "ignore") or "x"
    fd, tmp = tempfile.mkstemp(prefix=f".{stem}-", suffix=path.suffix, dir=path.parent or ".")
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return Path(tmp)


#: the names this process holds for a run that will replace them (:func:`hold`): fds
_HELD: dict[str, int] = {}


def hold(path: Path, option: str = "--out") -> None:
    """Hold the existing file ``path`` for this process until :func:`release` (or
    :func:`install`), so that another run asked to replace the same name at the same
    time is refused ("being written by another run") instead of both saying saved while
    one is lost. Taken as the options are checked, so that it spans the whole command;
    held once.

    The hold is an open-file-description write lock on the whole file (Linux's
    ``F_OFD_SETLK``): it excludes another labcli's hold and nothing else; HDF5's own
    ``flock`` locks (a reader's, a writer's) are separate locks, so a reader holding the
    old file open does not stop ``--force`` replacing it. Where that lock is not to be
    had (another system, a file this user may not write), nothing is held."""
    import fcntl
    import struct

    if os.path.abspath(path) in _HELD:
        return
    ofd_lock = getattr(fcntl, "F_OFD_SETLK", None)
    if ofd_lock is None:
        return
    try:
        fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
    except OSError:
        return  # not ours to write: replacing it needs only the folder, so nothing held
    # struct flock: l_type, l_whence, l_start, l_len (0: the whole file), l_pid (0)
    whole = struct.pack("hhqqi4x", fcntl.F_WRLCK, os.SEEK_SET, 0, 0, 0)
    busy = UsageError(
        f"{option}: {path} is being written by another run; give another name, or wait "
        "for that run to end"
    )
    try:
        fcntl.fcntl(fd, ofd_lock, whole)
        held, named = os.fstat(fd), os.stat(path)
    except OSError:
        os.close(fd)
        raise busy from None
    if (held.st_dev, held.st_ino) != (named.st_dev, named.st_ino):
        os.close(fd)  # replaced between the open and the lock: another run has it
        raise busy
    _HELD[os.path.abspath(path)] = fd


def release(path: Path | None) -> None:
    """Let go of a name :func:`hold` took (nothing if it holds none)."""
    if path is not None:
        fd = _HELD.pop(os.path.abspath(path), None)
        if fd is not None:
            os.close(fd)


def release_all() -> None:
    """Let go of every name this process holds (a command's end, however it ended)."""
    for fd in _HELD.values():
        os.close(fd)
    _HELD.clear()


def install(tmp: Path, path: Path, option: str = "--out") -> None:
    """Put the complete file ``tmp`` in place of ``path`` by a rename (atomic: a reader
    sees the old file or the new one, never a mix). Refused, with ``tmp`` removed, if
    ``path`` has become something labcli does not replace (:func:`check_replaceable`).
    A hold on ``path`` (:func:`hold`) ends with it."""
    release(path)
    try:
        check_replaceable(path, option)
    except UsageError:
        remove_own(tmp)
        raise
    os.replace(tmp, path)


def remove_own(path: Path | None) -> None:
    """Remove a file this command made (a temporary file, a reserved name): a regular
    file only, never anything else."""
    if path is not None and os.path.lexists(path) and stat.S_ISREG(os.lstat(path).st_mode):
        os.unlink(path)


def create_exclusive(path: Path, option: str = "--out") -> None:
    """Reserve ``path`` atomically (it must not exist); refused if another writer has it.
    Its missing folders are created."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        raise UsageError(
            f"{option}: {path} exists (another run may be writing it); give another name, "
            "or --force to overwrite it"
        ) from None
    except OSError as exc:
        raise UsageError(f"{option}: cannot write {path}: {exc.strerror or exc}") from None
    os.close(fd)


def write_replacing(path: Path, write: Callable[[Path], None], option: str = "--out") -> None:
    """Write ``path`` whole or not at all: ``write`` fills a temporary file beside it (of
    the same suffix, so that a figure's format follows the name), which then replaces
    ``path`` by a rename; if ``write`` fails the temporary file is removed and ``path``
    is untouched. A ``path`` that is not a regular file is refused
    (:func:`check_replaceable`), before and after the writing."""
    write_all([(Path(path), write)], option)


def write_all(files: Sequence[tuple[Path, Callable[[Path], None]]], option: str = "--out") -> None:
    """Write several files whole or not at all, as :func:`write_replacing` writes one:
    every file is written to its temporary file first, and only when all are complete
    are they renamed into place. If anything fails (a rename too), the temporary files
    are removed, and so are the files this call had already put where nothing was:
    a command that fails leaves none of its outputs."""
    from labcli.errors import LabcliError

    paths = [Path(p) for p, _ in files]
    for path in paths:
        check_replaceable(path, option)
    tmps: list[Path] = []
    placed: list[Path] = []
    current = paths[0] if paths else None
    try:
        for path, (_, write) in zip(paths, files, strict=True):
            current = path
            try:
                tmp = temporary_beside(path)
            except OSError as exc:
                raise UsageError(f"{option}: cannot write {path}: {exc.strerror or exc}") from None
            tmps.append(tmp)
            write(tmp)
        for path, tmp in zip(paths, tmps, strict=True):
            current = path
            new = not os.path.lexists(path)
            install(tmp, path, option)
            if new:
                placed.append(path)
    except BaseException as exc:
        for own in (*tmps, *placed):
            remove_own(own)
        if isinstance(exc, UsageError):
            raise
        if disk_full(exc):  # also a library's own error around one (h5py, savemat)
            raise LabcliError(f"{option}: the disk is full: {current} was not written") from None
        if isinstance(exc, OSError):
            raise LabcliError(
                f"{option}: writing {current} failed: {exc.strerror or exc}"
            ) from None
        raise


def disk_full(exc: BaseException) -> bool:
    """True for an error whose cause is a full disk or a file-size limit: its errno
    (ENOSPC, EFBIG, EDQUOT), or the words or errno of HDF5's message, along its chain."""
    import errno

    codes = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno in codes:
            return True
        text = str(seen).lower()
        if any(words in text for words in ("no space left", "file too large", "disk quota")):
            return True
        if any(f"errno = {code}" in text for code in codes):
            return True
        seen = seen.__cause__ or seen.__context__
    return False
