"""Files labcli writes: refused before any work when they cannot be written, and never
overwritten unless the user said ``--force``."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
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
        if path.is_dir():
            raise UsageError(f"{option}: {path} is a folder; give a file name")
        if path.exists() and not force:
            raise UsageError(
                f"{option}: {path} exists; give another name, or --force to overwrite it"
            )
        parent = path.parent if str(path.parent) else Path(".")
        if make_parents:
            parent = _existing_parent(parent)
            if parent != path.parent and not parent.is_dir():
                raise UsageError(f"{option}: cannot create the folder of {path}")
        elif not parent.is_dir():
            raise UsageError(f"{option}: the folder {parent} of {path} does not exist")
    probe_writable(parent, option, path)
    return path


def _existing_parent(path: Path) -> Path:
    for parent in (path, *path.parents):
        if parent.is_dir():
            return parent
    return Path(".")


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


def write_replacing(path: Path, write: Callable[[Path], None]) -> None:
    """Write ``path`` whole or not at all: ``write`` fills a temporary file beside it (of
    the same suffix, so that a figure's format follows the name), which then replaces
    ``path`` by a rename; if ``write`` fails the temporary file is removed and ``path``
    is untouched."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=path.suffix, dir=path.parent or ".")
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        if os.path.lexists(tmp) and Path(tmp).is_file():
            os.unlink(tmp)
        raise
