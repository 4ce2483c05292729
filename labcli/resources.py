"""Where the lab sheets and parameter files shipped with labcli are found.

In a wheel they are packaged under ``labcli/_data/{labs,params}``; in a source checkout
(an editable install) they are the repository's top-level ``labs/`` and ``data/params/``.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def _folders() -> tuple[Path, Path]:
    packaged = Path(str(resources.files("labcli"))) / "_data"
    if packaged.is_dir():
        return packaged / "labs", packaged / "params"
    repo = Path(__file__).resolve().parent.parent
    return repo / "labs", repo / "data" / "params"


def lab_sheet_folder() -> Path:
    """The folder of the shipped lab sheets."""
    return _folders()[0]


def lab_sheet_path(lab: str) -> Path:
    """Path of the shipped lab sheet ``labs/<lab>.toml``."""
    return _folders()[0] / f"{lab}.toml"


def shipped_params() -> dict[str, Path]:
    """The parameter files shipped with labcli by name: ``ip02``, ``ip02-ideal`` (also
    ``ideal``: a name without the ``ip02-`` prefix)."""
    out: dict[str, Path] = {}
    for path in sorted(_folders()[1].glob("*.toml")):
        out[path.stem] = path
        if path.stem.startswith("ip02-"):
            out.setdefault(path.stem.removeprefix("ip02-"), path)
    return out


def params_path(name: str = "ip02") -> Path:
    """Path of the shipped parameters file ``data/params/<name>.toml``."""
    return _folders()[1] / f"{name}.toml"
