"""Runs in and out: CSV and MATLAB .mat export, and import of responses recorded
elsewhere as format-1 runs."""

from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np

from labcli.errors import LabcliError, UsageError
from labcli.storage import BASE_SIGNALS, Run, RunPlan, RunWriter, flat_columns

_HEADER = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[(.*)\])?\s*$")


def export_csv(run: Run, folder: str | Path, force: bool = False) -> list[Path]:
    """One CSV per stored run with a header ``name [unit]``; returns the files written.

    An existing file is refused unless ``force``."""
    from labcli.outputs import check_output

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    subs = run.runs or [run]
    for i, sub in enumerate(subs):
        order = [s.name for s in BASE_SIGNALS if s.name in sub.signals]
        order += sorted(n for n in sub.signals if n not in order)
        cols = flat_columns({n: sub.signals[n] for n in order})
        if not cols:
            continue
        names = list(cols)
        units = [sub.units.get(n if n in sub.units else n.rsplit("_", 1)[0], "") for n in names]
        stem = Path(run.path).stem + (f"-run{i}" if run.runs else "")
        path = check_output(folder / f"{stem}.csv", "--csv", force)
        header = ",".join(f"{n} [{u}]" if u else n for n, u in zip(names, units, strict=True))
        data = np.column_stack([cols[n] for n in names])
        np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.10g")
        out.append(path)
    return out


def export_mat(run: Run, path: str | Path) -> Path:
    """A MATLAB .mat file: one variable per signal (``run<i>_<name>`` for multi-run
    files), ``predicted_<name>``, and ``meta`` (a struct of strings) with the metadata."""
    from scipy.io import savemat

    variables: dict[str, Any] = {}
    subs = run.runs or [run]
    for i, sub in enumerate(subs):
        prefix = f"run{i}_" if run.runs else ""
        for name, values in sub.signals.items():
            variables[f"{prefix}{name}"] = np.asarray(values, dtype=float)
        for name, values in sub.predicted.items():
            variables[f"{prefix}predicted_{name}"] = np.asarray(values, dtype=float)
    meta = {
        k: v if isinstance(v, str | int | float) else json.dumps(v)
        for k, v in run.attrs.items()
        if v is not None
    }
    meta["metrics"] = json.dumps(run.metrics)
    variables["meta"] = meta
    savemat(path, variables, do_compression=True, oned_as="column")
    return Path(path)


def _read_csv(path: Path, names: list[str] | None) -> dict[str, np.ndarray]:
    try:
        with open(path, encoding="utf-8") as f:
            first = f.readline()
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: cannot read it as text ({exc})") from None
    has_header = any(ch.isalpha() for ch in first.replace("e", "").replace("E", ""))
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1 if has_header else 0, ndmin=2)
    except ValueError as exc:
        raise UsageError(f"{path}: not a CSV of numbers ({exc})") from None
    if names is None:
        if not has_header:
            raise UsageError(f"{path}: no header row; name the columns with --columns t,x,ref")
        names = []
        for cell in first.strip().split(","):
            m = _HEADER.match(cell)
            names.append(m.group(1) if m else cell.strip())
    if len(names) != data.shape[1]:
        raise UsageError(f"--columns: {len(names)} names for {data.shape[1]} columns in {path}")
    return {n: data[:, j] for j, n in enumerate(names)}


def _read_mat(path: Path, names: list[str] | None) -> dict[str, np.ndarray]:
    from scipy.io import loadmat

    try:
        m = loadmat(path)
    except Exception as exc:  # noqa: BLE001 - scipy raises several kinds for a bad file
        raise UsageError(f"{path}: not a MATLAB .mat file ({exc})") from None
    found = {
        k: np.asarray(v, dtype=float).ravel()
        for k, v in m.items()
        if not k.startswith("__") and isinstance(v, np.ndarray) and v.dtype.kind in "fiu"
    }
    if names is not None:
        missing = [n for n in names if n not in found]
        if missing:
            raise UsageError(f"{path}: no variable {missing[0]!r} (it has {', '.join(found)})")
        found = {n: found[n] for n in names}
    return found


def import_file(
    path: str | Path,
    lab: str,
    columns: list[str] | None,
    out: str | Path,
    force: bool = False,
) -> tuple[Path, dict[str, Any]]:
    """Import a recorded response (CSV or .mat) as a format-1 run of ``lab``.

    Returns the run file and the metrics the lab's analysis computes on it.
    """
    from labcli.params import load_params
    from labcli.reanalysis import analyse_file

    path = Path(path)
    if not path.exists():
        raise UsageError(f"{path}: no such file")
    cols = _read_mat(path, columns) if path.suffix.lower() == ".mat" else _read_csv(path, columns)
    if "t" not in cols:
        raise UsageError(
            f"{path}: no time column t (columns: {', '.join(cols)}); name "
            "them with --columns, e.g. --columns t,x,ref"
        )
    t = np.asarray(cols["t"], dtype=float)
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise UsageError(f"{path}: the time column t must increase from sample to sample")
    n = len(t)
    rate = float((n - 1) / (t[-1] - t[0]))
    block: dict[str, np.ndarray] = {"t": t - t[0]}
    for spec in BASE_SIGNALS:  # only what the recording holds: the others stay empty
        if spec.name != "t" and spec.name in cols:
            values = np.asarray(cols[spec.name], dtype=float)
            if values.shape[0] != n:
                raise UsageError(
                    f"{path}: column {spec.name} has {values.shape[0]} samples, t has {n}"
                )
            block[spec.name] = values
    meta = {
        "lab": lab,
        "backend": "import",
        "command_line": shlex.join(["labcli", *sys.argv[1:]]),
        "source_file": str(path),
        "params": load_params().to_dict(),
        "sample_rate": rate,
        "duration": float(t[-1] - t[0]),
        "controller": {"type": "unknown (imported)"},
        "design": {"imported": True},
    }
    out = Path(out)
    if not force:
        from labcli.outputs import create_exclusive

        create_exclusive(out)
    writer = RunWriter(out, meta, [RunPlan()])
    writer.append(0, block)
    writer.finish("complete", None, {})
    (row,) = analyse_file(out)
    if row.error:
        raise LabcliError(f"{path}: imported, but the {lab} analysis failed: {row.error}")
    import h5py

    from labcli.storage import _write_attrs

    with h5py.File(out, "a") as f:
        _write_attrs(f["metrics"], row.metrics)
    return out, row.metrics
