"""Runs in and out: CSV and MATLAB .mat export, and import of responses recorded
elsewhere as format-1 runs."""

from __future__ import annotations

import re
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np

from labcli.errors import LabcliError, UsageError
from labcli.storage import BASE_SIGNALS, Run, RunPlan, RunWriter, SignalSpec, flat_columns

_HEADER = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[(.*)\])?\s*$")


def export_csv(run: Run, folder: str | Path, force: bool = False) -> list[Path]:
    """One CSV per stored run with a header ``name [unit]``, and ``<file>-metrics.csv``:
    a row per stored run (its label, status and every scalar metric). Returns the files
    written; an existing file is refused unless ``force``."""
    from labcli.outputs import check_distinct, check_output, write_all

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files: list[tuple[Path, Any]] = []
    subs = run.runs or [run]
    stem = Path(run.path).stem if run.path else "run"
    for i, sub in enumerate(subs):
        order = [s.name for s in BASE_SIGNALS if s.name in sub.signals]
        order += sorted(n for n in sub.signals if n not in order)
        cols = flat_columns({n: sub.signals[n] for n in order})
        if not cols:
            continue  # a run stored without signals (a Monte Carlo): its metrics only
        names = list(cols)
        units = [sub.units.get(n if n in sub.units else n.rsplit("_", 1)[0], "") for n in names]
        path = check_output(
            folder / f"{stem}{f'-run{i:03d}' if run.runs else ''}.csv", "--csv", force
        )
        header = ",".join(f"{n} [{u}]" if u else n for n, u in zip(names, units, strict=True))
        data = np.column_stack([cols[n] for n in names])
        files.append(
            (
                path,
                lambda p, data=data, header=header: np.savetxt(
                    p, data, delimiter=",", header=header, comments="", fmt="%.10g"
                ),
            )
        )
    metrics = check_output(folder / f"{stem}-metrics.csv", "--csv", force)
    files.append((metrics, _metrics_csv(subs)))
    inputs = [("run", run.path)] if run.path else []
    check_distinct([("--csv", path) for path, _ in files], inputs)
    write_all(files, "--csv")  # every file whole, or none of them
    return [path for path, _ in files]


def _metrics_csv(subs: list[Run]) -> Any:
    """What writes the metrics table of ``subs``: a row per stored run."""
    import csv

    keys: list[str] = []
    for sub in subs:
        for k, v in sub.metrics.items():
            if (v is None or isinstance(v, int | float)) and k not in keys:
                keys.append(k)

    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["run", "label", "status", *keys])
            for i, sub in enumerate(subs):
                m = sub.metrics
                w.writerow(
                    [
                        i,
                        sub.attrs.get("label", ""),
                        sub.status,
                        *("" if m.get(k) is None else m[k] for k in keys),
                    ]
                )

    return write


def matlab_value(value: Any) -> Any:
    """``value`` as MATLAB reads it: tables as structs (keys made valid names), None as
    NaN, lists of numbers as arrays, other lists as cell arrays.

    Examples
    --------
    >>> matlab_value({"rise_time": 0.42, "settling_time": None, "12": [1, 2]})
    {'rise_time': 0.42, 'settling_time': nan, 'x12': array([1., 2.])}
    """
    if value is None:
        return float("nan")
    if isinstance(value, dict):
        return {
            _field(k): _complex(v) if "poles" in str(k) else matlab_value(v)
            for k, v in value.items()
        }
    if isinstance(value, list | tuple):
        items = [matlab_value(v) for v in value]
        if items and all(isinstance(v, int | float) and not isinstance(v, bool) for v in items):
            return np.asarray(items, dtype=float)
        if items and all(isinstance(v, np.ndarray) for v in items):
            try:
                return np.asarray(items, dtype=float)
            except ValueError:
                pass
        cell = np.empty(len(items), dtype=object)
        cell[:] = items
        return cell
    return value


def _complex(value: Any) -> Any:
    """Poles as MATLAB holds them, complex numbers: a list of ``[re, im]`` pairs (how
    JSON keeps them) becomes a complex column; anything else as :func:`matlab_value`.

    Examples
    --------
    >>> _complex([[-1.9, 10.0], [-1.9, -10.0]])
    array([-1.9+10.j, -1.9-10.j])
    """
    pairs = np.asarray(value, dtype=object) if isinstance(value, list) else None
    if pairs is not None and pairs.ndim == 2 and pairs.shape[1] == 2 and len(pairs):
        try:
            numbers = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            return matlab_value(value)
        return numbers[:, 0] + 1j * numbers[:, 1]
    return matlab_value(value)


#: the longest name MATLAB takes for a variable or a struct's field (``namelengthmax``)
MATLAB_NAME_MAX = 63


def _field(key: Any) -> str:
    """A valid MATLAB name for ``key``: letters, digits and underscores, starting with a
    letter, at most :data:`MATLAB_NAME_MAX` characters. A longer name is shortened the
    same way every time: its start and 8 hex digits of its hash.

    Examples
    --------
    >>> _field("rise_time"), _field("12 runs")
    ('rise_time', 'x12_runs')
    >>> why = "aborted: cart stopped short of the end stop: at x = +0.31 m and 0.92 m/s"
    >>> len(_field(why)), _field(why) == _field(why), _field(why)[-9:-8]
    (63, True, '_')
    """
    import hashlib

    name = _valid_name(key)
    if len(name) <= MATLAB_NAME_MAX:
        return name
    digest = hashlib.sha1(str(key).encode()).hexdigest()[:8]
    return f"{name[: MATLAB_NAME_MAX - 9]}_{digest}"


def _valid_name(key: Any) -> str:
    """``key`` as a MATLAB name of any length: word characters, starting with a letter."""
    name = re.sub(r"\W", "_", str(key))
    return name if name[:1].isalpha() else f"x{name}"


def _long_names(value: Any, out: dict[str, str]) -> None:
    """Every key of ``value`` (nested tables and lists) that :func:`_field` shortens, as
    ``short: full``: kept beside the data so that the full names are not lost."""
    if isinstance(value, dict):
        for k, v in value.items():
            if _field(k) != _valid_name(k):  # shortened
                out[_field(k)] = str(k)
            _long_names(v, out)
    elif isinstance(value, list | tuple):
        for v in value:
            _long_names(v, out)


def export_mat(run: Run, path: str | Path) -> Path:
    """A MATLAB .mat file: a run's signals as variables (``t``, ``x``, ...) and its
    prediction as ``predicted_<name>``; a file of several runs as ``runs``, a struct array
    (``runs(i).signals.x``, ``runs(i).predicted.x``, ``runs(i).metrics.rise_time``, ...);
    and ``meta``, a struct of the metadata in which ``meta.design``, ``meta.metrics``,
    ``meta.predicted`` and ``meta.params`` are numeric structs (NaN for a missing value,
    poles complex) and ``meta.units`` the units of the signals."""
    from scipy.io import savemat

    variables: dict[str, Any] = {}
    subs = run.runs or [run]
    if not run.runs:
        for name, values in run.signals.items():
            variables[name] = np.asarray(values, dtype=float)
        for name, values in run.predicted.items():
            variables[f"predicted_{name}"] = np.asarray(values, dtype=float)
    else:
        fields = ("label", "status", "settings", "signals", "predicted", "metrics")
        records = np.empty(len(subs), dtype=[(f, object) for f in fields])  # a struct array
        for i, sub in enumerate(subs):
            records[i] = (
                str(sub.attrs.get("label", "")),
                sub.status,
                matlab_value(sub.attrs.get("settings") or {}),
                {k: np.asarray(v, dtype=float) for k, v in sub.signals.items()},
                {k: np.asarray(v, dtype=float) for k, v in sub.predicted.items()},
                matlab_value(sub.metrics),
            )
        variables["runs"] = records
    meta = {
        _field(k): v if isinstance(v, str | int | float) else matlab_value(v)
        for k, v in run.attrs.items()
        if v is not None
    }
    meta["metrics"] = matlab_value(run.metrics)
    meta["predicted"] = matlab_value(run.attrs.get("predicted_metrics") or {})
    meta["units"] = {_field(k): v for k, v in (subs[0].units or {}).items()}
    shortened: dict[str, str] = {}
    for source in (run.attrs, run.metrics, *(sub.metrics for sub in subs)):
        _long_names(source, shortened)
    if shortened:  # MATLAB's names are at most 63 characters: the full ones beside them
        meta["long_names"] = shortened
    variables["meta"] = meta
    from labcli.outputs import write_replacing

    write_replacing(
        Path(path),
        lambda p: savemat(
            p, variables, do_compression=True, oned_as="column", long_field_names=True
        ),
        "--mat",
    )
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


#: names a recording's time goes by: labcli's, MATLAB's and Simulink's (``tout``)
TIME_NAMES = ("t", "time", "tout")


def _label_names(label: Any, width: int) -> list[str] | None:
    """The names a Simulink (or QUARC) label gives the ``width`` columns of a signal:
    ``x``, ``<x, ref>``, ``x,ref`` or a cell of them; a label's unit in brackets or
    parentheses is dropped (``Cart Position (m)`` is ``cart_position``). None when the
    label does not name every column."""
    if isinstance(label, np.ndarray):
        parts = [str(v) for v in label.ravel()]
    else:
        parts = str(label or "").strip().strip("<>").split(",")
    names = []
    for part in parts:
        part = re.sub(r"[\[(].*?[\])]", "", part).strip()
        name = re.sub(r"\W+", "_", part).strip("_").lower()
        if not name:
            return None
        names.append(name if name[:1].isalpha() else f"x{name}")
    return names if len(names) == width and len(set(names)) == width else None


def _read_mat(path: Path, names: list[str] | None) -> tuple[dict[str, np.ndarray], dict]:
    """The columns of a MATLAB .mat file, under the names the file gives them, and the
    other names they may be called by (``{alias: column}``).

    The layouts Simulink's To Workspace block (or QUARC's) writes:

    - a Structure With Time (``var.time``, ``var.signals.values``): a one-column signal
      is the column ``var``, also called by its ``signals.label``; the columns of a
      Mux'd one are named by its label (``<x, ref>``) when it names each, else
      ``var[0]``, ``var[1]``, ... (and those are aliases of the labelled ones);
      several structures for one run must share their times;
    - plain vectors, one column each, named after the variable (``tout``, the time,
      keeps its name);
    - one N-by-k array whose columns ``names`` (``--columns``) name.

    A structure's ``time`` is the time of the run (the column ``time``) when the file
    has no vector ``t``, ``time`` or ``tout`` of its own.
    """
    from scipy.io import loadmat
    from scipy.io.matlab import mat_struct

    try:
        m = loadmat(path, squeeze_me=True, struct_as_record=False)
    except Exception as exc:
        raise UsageError(f"{path}: not a MATLAB .mat file ({exc})") from None
    found: dict[str, np.ndarray] = {}
    aliases: dict[str, str] = {}
    times: dict[str, np.ndarray] = {}
    for var, value in m.items():
        if var.startswith("__"):
            continue
        if isinstance(value, mat_struct) and hasattr(value, "signals"):
            signals = value.signals
            parts = list(signals) if isinstance(signals, np.ndarray) else [signals]
            blocks = [_columns_of(np.asarray(p.values, dtype=float)) for p in parts]
            values = np.concatenate(blocks, axis=1)
            width = values.shape[1]
            labels = [getattr(p, "label", "") for p in parts]
            named = _label_names(labels[0] if len(parts) == 1 else np.array(labels), width)
            if width == 1:
                found[var] = values[:, 0]
                if named and named[0] != var:
                    aliases.setdefault(named[0], var)
            else:
                for c in range(width):
                    column = named[c] if named else f"{var}[{c}]"
                    found[column] = values[:, c]
                    if named:
                        aliases[f"{var}[{c}]"] = column
            t = getattr(value, "time", None)
            if t is not None and np.size(t) > 1:
                times[var] = np.asarray(t, dtype=float).ravel()
        elif isinstance(value, np.ndarray) and value.dtype.kind in "fiu" and value.size > 1:
            values = _columns_of(np.asarray(value, dtype=float))
            if values.shape[1] == 1:
                found[var] = values[:, 0]
            elif names is not None:
                if len(names) != values.shape[1]:
                    raise UsageError(
                        f"{path}: {var} has {values.shape[1]} columns, --columns names {len(names)}"
                    )
                found.update({n: values[:, c] for c, n in enumerate(names)})
                names = None
            else:
                raise UsageError(
                    f"{path}: {var} is a {values.shape[0]}-by-{values.shape[1]} array: name "
                    "its columns with --columns, e.g. --columns t,x,ref"
                )
    if not any(n in found for n in TIME_NAMES) and times:
        first = next(iter(times.values()))
        for var, t in times.items():
            if len(t) != len(first) or not np.allclose(t, first):
                raise UsageError(
                    f"{path}: {var}.time differs from the others: the variables are not one run"
                )
        found["time"] = first
    if "t" not in found:  # t names the time, whatever the file calls it
        aliases.setdefault("t", next((n for n in TIME_NAMES[1:] if n in found), "t"))
    if names is not None:  # --columns names the variables to keep, in order
        missing = [n for n in names if aliases.get(n, n) not in found]
        if missing:
            raise UsageError(f"{path}: no variable {missing[0]!r} (it has {', '.join(found)})")
        found = {n: found[aliases.get(n, n)] for n in names}
    return found, aliases


def _columns_of(values: np.ndarray) -> np.ndarray:
    """A signal's samples as rows (N-by-k), whichever way MATLAB stored it."""
    if values.ndim == 1:
        return values[:, None]
    if values.ndim == 3:  # Simulink's N-by-1-by-k for matrix signals
        return values.reshape(values.shape[0], -1)
    return values if values.shape[0] >= values.shape[1] else values.T


def parse_map(text: str | None) -> dict[str, str]:
    """``x=cart_pos,theta=pend`` -> {"x": "cart_pos", "theta": "pend"}: which column of
    the recording each labcli signal is.

    Examples
    --------
    >>> parse_map("x=cart_pos, theta=pend")
    {'x': 'cart_pos', 'theta': 'pend'}
    """
    if not text:
        return {}
    out: dict[str, str] = {}
    known = {s.name for s in BASE_SIGNALS}
    for item in text.split(","):
        name, eq, source = item.strip().partition("=")
        if not eq or not name or not source:
            raise UsageError(f"--map: {item.strip()!r} is not NAME=VARIABLE, e.g. x=cart_pos")
        if name not in known:
            raise UsageError(
                f"--map: {name!r} is not a signal; use one of {', '.join(sorted(known))}"
            )
        out[name] = source.strip()
    return out


def _width(values: np.ndarray) -> int:
    return int(np.prod(values.shape[1:], dtype=int))


def _assembled(cols: dict[str, np.ndarray], n: int, path: Path) -> dict[str, np.ndarray]:
    """The columns as signals: ``name_0``, ``name_1``, ... (as :func:`export_csv` and
    :func:`~labcli.storage.flat_columns` flatten a signal of several values per sample)
    become one signal ``name`` of shape ``(n, k)``, unless ``name`` is a column too."""
    out: dict[str, np.ndarray] = {}
    taken: set[str] = set()
    for name in cols:
        m = re.fullmatch(r"(.+)_0", name)
        if not m or m.group(1) in cols:
            continue
        stem, parts = m.group(1), []
        while f"{stem}_{len(parts)}" in cols:
            parts.append(f"{stem}_{len(parts)}")
        if len(parts) > 1:
            out[stem] = np.column_stack([np.asarray(cols[p], dtype=float) for p in parts])
            taken.update(parts)
    for name, values in cols.items():
        if name not in taken:
            out[name] = np.asarray(values, dtype=float)
    for name, values in out.items():
        if values.shape[0] != n:
            raise UsageError(f"{path}: column {name} has {values.shape[0]} samples, t has {n}")
    return out


def _check_analysable(
    lab: str, block: dict[str, np.ndarray], cols: dict[str, np.ndarray], path: Path
) -> None:
    """Refuse, before anything is written, a recording without a signal the lab's
    analysis reads."""
    from labcli.labs.registry import get_lab

    spec = get_lab(lab, "--lab")
    optional = set(spec.spec.OPTIONAL_SIGNALS or ())
    missing = [name for name in spec.signals if name not in block and name not in optional]
    if missing:
        raise UsageError(
            f"{path}: the {lab} analysis reads {', '.join(missing)}, which it does not have "
            f"(it has {', '.join(cols)}); name the column with --map {missing[0]}=COLUMN"
        )


def import_file(
    path: str | Path,
    lab: str,
    columns: list[str] | None,
    out: str | Path,
    force: bool = False,
    mapping: dict[str, str] | None = None,
) -> tuple[Path, dict[str, Any]]:
    """Import a recorded response (CSV or .mat) as a format-1 run of ``lab``.

    Every column is kept as a signal (``name_0``, ``name_1``, ... as one signal of
    several values per sample, as :func:`export_csv` writes them), so that an exported
    run comes back whole. A recording without a signal the lab's analysis reads is
    refused before anything is written; the run file is written whole or not at all
    (beside its name, then renamed), so a failed import leaves no file behind.

    Returns the run file and the metrics the lab's analysis computes on it.
    """
    from labcli.params import load_params
    from labcli.reanalysis import analyse_file

    path = Path(path)
    if not path.exists():
        raise UsageError(f"{path}: no such file")
    aliases: dict[str, str] = {}
    if path.suffix.lower() == ".mat":
        cols, aliases = _read_mat(path, columns)
    else:
        cols = _read_csv(path, columns)
    for name, source in (mapping or {}).items():
        column = aliases.get(source, source)
        if column not in cols:
            raise UsageError(f"--map: {path} has no {source!r} (it has {', '.join(cols)})")
        cols[name] = cols.pop(column)
    for name, column in aliases.items():  # a label naming a signal: no --map needed
        if name in {s.name for s in BASE_SIGNALS} and name not in cols and column in cols:
            cols[name] = cols.pop(column)
    if "t" not in cols:  # the time under MATLAB's or Simulink's name
        for name in TIME_NAMES[1:]:
            if name in cols:
                cols["t"] = cols.pop(name)
                break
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
    signals = _assembled(cols, n, path)
    base = {spec.name: spec for spec in BASE_SIGNALS}
    block: dict[str, np.ndarray] = {"t": t - t[0]}
    extra = []
    for name, values in signals.items():  # every signal the recording holds
        if name == "t":
            continue
        spec = base.get(name)
        if spec is None:
            spec = SignalSpec(name, "", f"imported from {path.name}", values.shape[1:])
            extra.append(spec)
        elif values.shape[1:] != spec.shape:
            raise UsageError(
                f"{path}: signal {name} has {_width(values)} column(s) per sample, "
                f"{_width(np.empty((1, *spec.shape)))} expected"
            )
        block[name] = values
    _check_analysable(lab, block, cols, path)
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
    if "ref" in block:  # what the reference was, read from its samples
        from labcli.signals import recorded_reference

        reference = recorded_reference(block["t"], block["ref"])
        if reference is not None:
            meta["reference"] = reference
            if reference["kind"] == "step":  # as the step labs' designs name it
                meta["design"].update(step=reference["amplitude"], step_time=reference["start"])
    out = Path(out)
    reserved = False
    if not force:
        from labcli.outputs import create_exclusive

        create_exclusive(out)
        reserved = True
    rows: list[Any] = []

    def write(tmp: Path) -> None:
        import h5py

        from labcli.storage import _write_attrs

        writer = RunWriter(tmp, meta, [RunPlan()], signals=extra)
        writer.append(0, block)
        writer.finish("complete", None, {})
        (row,) = analyse_file(tmp)
        if row.error:
            error = row.error.replace(str(tmp), str(out))
            raise LabcliError(f"{path}: the {lab} analysis of it failed: {error}")
        with h5py.File(tmp, "a") as f:
            _write_attrs(f["metrics"], row.metrics)
        rows.append(row)

    from labcli.outputs import write_replacing

    try:
        write_replacing(out, write)  # whole or not at all
    except BaseException:
        if reserved and out.is_file() and out.stat().st_size == 0:
            out.unlink()  # the empty name this import reserved
        raise
    row = rows[0]
    return out, row.metrics
