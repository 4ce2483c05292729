"""Lab sheets: ``labs/<lab>.toml``, one per lab, holding its defaults, limits,
specifications and the course's reference values."""

from __future__ import annotations

import tomllib
from functools import cache
from typing import Any

from labcli.errors import ParamsError
from labcli.resources import lab_sheet_path


@cache
def load_sheet(lab: str) -> dict[str, Any]:
    """The parsed lab sheet of ``lab`` (e.g. ``"step-p"``)."""
    from labcli.labs.registry import find_lab

    known = find_lab(lab)
    path = known.sheet_path if known is not None else lab_sheet_path(lab)
    try:
        sheet = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ParamsError(f"no lab sheet for {lab!r} at {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParamsError(f"lab sheet {path} is not valid TOML: {exc}") from None
    for table in ("lab", "defaults"):
        if table not in sheet:
            raise ParamsError(f"lab sheet {path}: missing table [{table}]")
    return sheet


def default(lab: str, key: str) -> Any:
    """One default of a lab, from its sheet's ``[defaults]`` table."""
    try:
        return load_sheet(lab)["defaults"][key]
    except KeyError:
        raise ParamsError(f"lab sheet {lab}.toml: missing defaults.{key}") from None
