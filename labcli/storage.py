"""The run file, format 1: one HDF5 file per command, streamed while the run goes.

Layout (see docs/run-format.md): root attributes describe the run; ``/signals`` holds
the measured signals, ``/predicted`` the model's response on the same names, and the
attributes of ``/metrics`` the results. A command that makes several runs stores each
under ``/runs/<i>`` with the same layout and its combined result in ``/metrics``.

Samples are appended in chunks and the file is flushed after each block, which leaves it
consistent on disk: a file whose writer was killed opens in any HDF5 reader (plain
``h5py.File(path, "r")``, ``h5dump``, MATLAB) with every flushed sample, its status still
``running``. The file uses the oldest superblock and object formats (HDF5 1.8 readers open
it) and no single-writer/multiple-reader mode, whose flags a killed writer would leave
set. While the run goes the writer holds HDF5's file lock; :func:`open_run_file` reads a
live file without taking the lock. After the run the file is reopened to write the status,
the metrics and how the run stopped.
"""

from __future__ import annotations

import errno
import json
import math
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labcli import __version__
from labcli.errors import InputFileError, RunFileError, UsageError
from labcli.records import Window, first_not_increasing

if TYPE_CHECKING:
    import h5py

FORMAT_NAME = "labcli-run"
FORMAT_VERSION = "2.2"
FORMAT_MAJOR = 2


@dataclass(frozen=True)
class SignalSpec:
    """One recorded signal: its name, unit, meaning and per-sample shape."""

    name: str
    unit: str
    description: str
    shape: tuple[int, ...] = ()
    dtype: str = "f8"


#: Signals every run records.
BASE_SIGNALS: tuple[SignalSpec, ...] = (
    SignalSpec("t", "s", "time since the start of the run"),
    SignalSpec("x", "m", "cart position, from the cart encoder"),
    SignalSpec("theta", "rad", "pendulum angle from upright, from the pendulum encoder"),
    SignalSpec("u", "V", "motor voltage applied (after clipping and the supervisor)"),
    SignalSpec("u_cmd", "V", "motor voltage commanded by the controller"),
    SignalSpec("ref", "m", "cart position reference"),
    SignalSpec("counts", "counts", "raw encoder counts (cart, pendulum)", (2,)),
    SignalSpec("xdot_est", "m/s", "cart velocity, filtered derivative of x"),
    SignalSpec("thetadot_est", "rad/s", "pendulum rate, filtered derivative of theta"),
    SignalSpec("compute_time", "s", "time from reading the sample to writing the output"),
    SignalSpec(
        "sample_age",
        "s",
        "how long the sample waited in the board's buffer before it was read (0: at once)",
    ),
    SignalSpec("acted", "", "1 if the loop acted on the sample, 0 if it was too old (a pause)"),
)


@dataclass
class RunPlan:
    """What one stored run will hold: a label, its settings and its prediction."""

    label: str = ""
    settings: dict[str, Any] = field(default_factory=dict)
    predicted: dict[str, np.ndarray] = field(default_factory=dict)
    #: the limited prediction (the ideal rig: voltage limit, sampled controller)
    limited: dict[str, np.ndarray] = field(default_factory=dict)
    #: the prediction on the params file's own realism (with ``--params``)
    rig: dict[str, np.ndarray] = field(default_factory=dict)


def utc_now() -> str:
    """Current time in UTC, ISO 8601 with a Z suffix."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def default_run_path(lab: str, folder: str | Path = "runs") -> Path:
    """A new file ``runs/<date>-<time>-<lab>[-i].h5``, reserved atomically (created empty
    with O_EXCL), so that runs started together in one folder never share a file."""
    import os

    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create the runs folder {folder}: {exc.strerror}") from None
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    for i in range(10_000):
        path = folder / (f"{stamp}-{lab}.h5" if i == 0 else f"{stamp}-{lab}-{i}.h5")
        try:
            os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
        except FileExistsError:
            continue
        except OSError as exc:
            raise UsageError(f"cannot write a run file in {folder}: {exc.strerror}") from None
        return path
    raise UsageError(f"{folder}: no free run file name for {stamp}-{lab}")


def _json(value: Any) -> str:
    return json.dumps(value, default=_to_jsonable)


def _to_jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, complex):
        return [value.real, value.imag]
    raise TypeError(f"cannot store {type(value).__name__} in a run file")


def _write_attrs(target: Any, values: Mapping[str, Any], none_is_nan: bool = False) -> None:
    """Store numbers, booleans and strings natively; lists and dicts as JSON; None as
    JSON null, or with ``none_is_nan`` (metrics) as NaN, so that a metric is always a
    number."""
    for key, value in values.items():
        if value is None and none_is_nan:
            target.attrs[key] = np.nan
            continue
        if isinstance(value, bool | np.bool_):
            target.attrs[key] = bool(value)
        elif isinstance(value, int | float | np.integer | np.floating) and not isinstance(
            value, bool
        ):
            target.attrs[key] = value
        elif isinstance(value, str):
            target.attrs[key] = value
        else:
            target.attrs[key] = _json(value)


def json_roundtrip(values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` as a run file's attributes read back: containers through JSON (tuples
    become lists, numpy values plain numbers)."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, bool | np.bool_):
            out[key] = bool(value)
        elif isinstance(value, int | float | np.integer | np.floating):
            out[key] = value.item() if isinstance(value, np.generic) else value
        elif isinstance(value, str):
            out[key] = _decode(value)
        else:
            out[key] = json.loads(_json(value))
    return out


def _decode(text: str) -> Any:
    """Strings are stored as they are; containers and null as JSON."""
    if text == "null" or text[:1] in "[{":
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text
    return text


def _read_attrs(target: Any, path: Any = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in target.attrs:
        try:
            value = target.attrs[key]
            if isinstance(value, bytes | np.bytes_):
                value = bytes(value).decode()
        except (UnicodeDecodeError, OSError, TypeError, ValueError) as exc:
            raise RunFileError(
                f"{path}: attribute {key!r} of {target.name} is unreadable "
                f"({type(exc).__name__}: not UTF-8 text?)"
            ) from None
        if isinstance(value, str):
            try:
                out[key] = _decode(value)
            except RecursionError:
                raise RunFileError(
                    f"{path}: attribute {key!r} of {target.name} nests deeper than any run "
                    "file's (hostile or damaged JSON)"
                ) from None
        elif isinstance(value, np.generic):
            out[key] = value.item()
        else:
            out[key] = value
    return out


class RunWriter:
    """Writes one run file while the runs go.

    Parameters
    ----------
    path
        File to create (its folder is created).
    meta
        Root attributes: lab, command_line, backend, params, controller, design, ...
    plans
        One :class:`RunPlan` per stored run; one plan is the single-run layout.
    signals
        Signals recorded per sample, beyond :data:`BASE_SIGNALS`.
    chunk
        Samples per HDF5 chunk.
    store_signals
        False stores no per-sample signals (only predictions, metrics and metadata).
    counts_dtype
        numpy dtype of the raw counts: ``i8`` from a board or a quantising simulator.
    """

    def __init__(
        self,
        path: str | Path,
        meta: Mapping[str, Any],
        plans: list[RunPlan],
        signals: Iterable[SignalSpec] = (),
        chunk: int = 500,
        store_signals: bool = True,
        counts_dtype: str = "f8",
    ) -> None:
        import h5py

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.specs = {s.name: s for s in (*BASE_SIGNALS, *signals)}
        self.specs["counts"] = replace(self.specs["counts"], dtype=counts_dtype)
        self.multi = len(plans) > 1
        self.n_runs = len(plans)
        self.width = max(3, len(str(len(plans) - 1)))
        self.lengths = [0] * self.n_runs
        self._unflushed = 0  # bytes appended since the last flush
        # small chunk caches: samples are appended once and never re-read while writing
        self._file = h5py.File(self.path, "w", libver=("earliest", "v108"), rdcc_nbytes=64 * 1024)
        try:
            self._create(meta, plans, chunk, store_signals)
        except BaseException:
            self.abandon()  # e.g. a full disk: release the file before anything else
            raise

    def _create(
        self, meta: Mapping[str, Any], plans: list[RunPlan], chunk: int, store_signals: bool
    ) -> None:
        f = self._file
        predictions = sum(
            np.asarray(v).nbytes
            for p in plans
            for v in (*p.predicted.values(), *p.limited.values(), *p.rig.values())
        )
        self.check_room(predictions)
        _write_attrs(
            f,
            {
                "format": FORMAT_NAME,
                "format_version": FORMAT_VERSION,
                "labcli_version": __version__,
                "created": utc_now(),
                "status": "running",
                "reason": "",
                "n_runs": self.n_runs,
                "signals_stored": store_signals,
                **meta,
            },
        )
        f.create_group("metrics")
        self._datasets: list[dict[str, h5py.Dataset]] = []
        for i, plan in enumerate(plans):
            group = f.create_group(self.group(i)) if self.multi else f
            if self.multi:
                _write_attrs(
                    group,
                    {
                        "label": plan.label,
                        "settings": plan.settings,
                        "status": "running",
                        "reason": "",
                    },
                )
                group.create_group("metrics")
            sig = group.create_group("signals")
            sets = {}
            for spec in self.specs.values() if store_signals else ():
                ds = sig.create_dataset(
                    spec.name,
                    shape=(0, *spec.shape),
                    maxshape=(None, *spec.shape),
                    chunks=(chunk, *spec.shape),
                    dtype=spec.dtype,
                )
                ds.attrs["unit"] = spec.unit
                ds.attrs["description"] = spec.description
                sets[spec.name] = ds
            self._datasets.append(sets)
            for where, values_of, what in (
                ("predicted", plan.predicted, "model prediction"),
                ("predicted_limited", plan.limited, "limited prediction (the ideal rig)"),
                ("predicted_rig", plan.rig, "prediction on the params file's own realism"),
            ):
                if where != "predicted" and not values_of:
                    continue
                pred = group.create_group(where)
                for name, values in values_of.items():
                    ds = pred.create_dataset(name, data=np.asarray(values))
                    spec = self.specs.get(name)
                    ds.attrs["unit"] = spec.unit if spec else ""
                    ds.attrs["description"] = f"{what}: {spec.description}" if spec else what
        f.flush()

    def room(self) -> float:
        """Bytes the file may still grow by: the free space of its disk, and the process's
        file-size limit (RLIMIT_FSIZE) where there is one."""
        import resource

        size = max(self.path.stat().st_size, self._file.id.get_filesize())
        disk = os.statvfs(self.path.parent)
        free = float(disk.f_bavail * disk.f_frsize)
        limit, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
        if limit != resource.RLIM_INFINITY:
            free = min(free, limit - size)
        return free

    def check_room(self, nbytes: int) -> None:
        """Refuse to write ``nbytes`` more unless the file keeps a reserve for what the end
        of the run writes (status, metrics): a full disk stops the run with the file
        complete up to its last flush, instead of leaving it truncated."""
        datasets = sum(len(sets) for sets in getattr(self, "_datasets", ()))
        if self.room() < nbytes + RESERVE + DATASET_RESERVE * datasets:
            raise OSError(errno.ENOSPC, f"No space left on device for {self.path}")

    def group(self, i: int) -> str:
        """The group of stored run ``i``: ``runs/000``, zero-padded so that viewers list
        them in order."""
        return f"runs/{i:0{self.width}d}"

    def append(self, run: int, block: Mapping[str, np.ndarray], start: int | None = None) -> None:
        """Write samples of stored run ``run`` (arrays with samples on axis 0) from sample
        ``start`` on (None: after those the dataset has). Writing the same piece at the
        same ``start`` again is harmless: a write cut short by a signal is redone whole.

        Raises OSError (ENOSPC) before writing when the disk (or the file-size limit)
        would leave less than the reserve for the end of the run.
        """
        sets = self._datasets[run]
        nbytes = sum(np.asarray(v).nbytes for v in block.values())
        # what was appended since the last flush may still be in HDF5's chunk cache, not
        # yet in the file: it needs its room too
        self.check_room(nbytes + self._unflushed + CHUNK_SLACK)
        self._unflushed += nbytes
        for name, values in block.items():
            ds = sets[name]
            at = ds.shape[0] if start is None else start  # each dataset grows on its own
            n = len(values)
            if ds.shape[0] < at + n:
                ds.resize((at + n, *ds.shape[1:]))
            ds[at : at + n] = values
            self.lengths[run] = max(self.lengths[run], at + n)

    def flush(self) -> None:
        """Make every appended sample durable (readable after a crash)."""
        self._file.flush()
        self._unflushed = 0

    def close_stream(
        self,
        status: str,
        reason: str | None,
        runs: list[tuple[str, str | None]] | None = None,
        stop: Mapping[str, Any] | None = None,
    ) -> None:
        """End the streaming phase: every sample flushed, the file closed and reopened
        to record how the run ended (``runs``: status and reason per stored run; ``stop``:
        when the run stopped and the voltage written then)."""
        import h5py

        self._file.flush()
        self._file.close()
        with h5py.File(self.path, "a") as f:
            _write_attrs(f, {"status": status, "reason": reason or ""})
            if stop is not None:
                _write_attrs(f, {"stop": dict(stop)})
            if self.multi and runs is not None:
                for i, (run_status, run_reason) in enumerate(runs):
                    _write_attrs(
                        f[self.group(i)], {"status": run_status, "reason": run_reason or ""}
                    )

    def write_results(
        self,
        metrics: Mapping[str, Any],
        per_run: list[Mapping[str, Any]] | None = None,
        extra: Mapping[str, Any] | None = None,
        table: str | None = None,
    ) -> None:
        """Write the metrics (combined, and per stored run of a multi-run file) and
        ``extra`` root attributes, after :meth:`close_stream`; with ``table``, also the
        per-run metrics as one table dataset of that name (a row per run)."""
        import h5py

        with h5py.File(self.path, "a") as f:
            if extra:
                _write_attrs(f, extra)
            _write_attrs(f["metrics"], metrics, none_is_nan=True)
            if self.multi and per_run is not None:
                for i, run_metrics in enumerate(per_run):
                    _write_attrs(f[f"{self.group(i)}/metrics"], run_metrics, none_is_nan=True)
                if table:
                    _write_table(f, table, per_run)

    def finish(
        self,
        status: str,
        reason: str | None,
        metrics: Mapping[str, Any],
        runs: list[tuple[str, str | None, Mapping[str, Any]]] | None = None,
        extra: Mapping[str, Any] | None = None,
    ) -> None:
        """:meth:`close_stream` and :meth:`write_results` in one call (``runs`` gives
        status, reason and metrics per stored run)."""
        self.close_stream(status, reason, [(s, r) for s, r, _ in runs] if runs else None)
        self.write_results(metrics, [m for _, _, m in runs] if runs else None, extra)

    def abandon(self) -> None:
        """Close without finishing (used only when finishing itself failed)."""
        try:
            self._file.close()
        except Exception:
            pass


def open_run_file(path: str | Path) -> h5py.File:
    """Open a run file for reading, also one whose writer died mid-run.

    Raises
    ------
    InputFileError
        If the path does not exist, is not HDF5, or cannot be opened (truncated,
        damaged): the input is unreadable (exit 2).
    """
    import h5py

    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: no such file")
    if path.is_dir():
        raise InputFileError(f"{path}: is a folder, not a run file")
    try:
        hdf5 = h5py.is_hdf5(path)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not hdf5:
        raise InputFileError(f"{path}: not an HDF5 file, so not a labcli run")
    try:
        return h5py.File(path, "r", rdcc_nbytes=64 * 1024)
    except OSError as exc:
        message = str(exc)
        if "unable to lock file" in message:  # a run still writing it: read what is flushed
            try:
                return h5py.File(path, "r", rdcc_nbytes=64 * 1024, locking=False)
            except OSError as exc2:
                raise InputFileError(f"{path}: damaged run file ({_short(exc2)})") from None
        if "already open for write" in message or "consistency flags" in message:
            # format 1.0 files were written in SWMR mode: a killed writer left its flags set
            try:
                return h5py.File(path, "r", swmr=True, rdcc_nbytes=64 * 1024)
            except OSError as exc2:
                raise InputFileError(f"{path}: damaged run file ({_short(exc2)})") from None
        if "truncated" in message:
            raise InputFileError(f"{path}: truncated run file ({_short(exc)})") from None
        raise InputFileError(f"{path}: damaged run file ({_short(exc)})") from None


def _short(exc: Exception) -> str:
    text = str(exc).split("(", 1)[-1].rstrip(")") if "(" in str(exc) else str(exc)
    return text.strip()


@dataclass
class Run:
    """A stored run: its metadata, signals, prediction and metrics.

    Multi-run files have ``runs``: one :class:`Run` per stored run (without ``runs``).
    """

    path: Path | None
    attrs: dict[str, Any]
    signals: dict[str, np.ndarray]
    predicted: dict[str, np.ndarray]
    metrics: dict[str, Any]
    units: dict[str, str]
    runs: list[Run] = field(default_factory=list)
    #: the limited prediction's signals (``/predicted_limited``; empty before format 2.1)
    predicted_limited: dict[str, np.ndarray] = field(default_factory=dict)
    #: the prediction on the params file's own realism (``/predicted_rig``, runs made with
    #: ``--params``; empty otherwise)
    predicted_rig: dict[str, np.ndarray] = field(default_factory=dict)
    #: the open run file a long run's signals are read from by slices
    #: (``read_run(lazy=True)``); :meth:`close` closes it
    source: Any = field(default=None, repr=False, compare=False)

    def close(self) -> None:
        """Close the file the signals of a lazily read run are read from (nothing for a
        run in memory)."""
        if self.source is not None:
            self.source.close()
            self.source = None

    @property
    def design(self) -> dict[str, Any]:
        """The design the run was made with (the lab's ``--json`` ``design``)."""
        return dict(self.attrs.get("design") or {})

    @property
    def lab(self) -> str:
        """The lab that made the run, e.g. ``step-p``."""
        return str(self.attrs.get("lab", ""))

    @property
    def status(self) -> str:
        """complete, interrupted, aborted, or incomplete (the writer died)."""
        status = str(self.attrs.get("status", ""))
        return "incomplete" if status == "running" else status

    @property
    def reason(self) -> str | None:
        """Why the run ended early, or None."""
        if str(self.attrs.get("status", "")) == "running":
            return "the process ended without closing the run (killed or crashed)"
        return self.attrs.get("reason") or None

    @property
    def duration(self) -> float:
        """Recorded length [s] (0 for an empty run)."""
        t = self.signals.get("t")
        if t is None or len(t) == 0:
            return max((r.duration for r in self.runs), default=0.0)
        return float(t[-1] - t[0]) + 1.0 / float(self.attrs.get("sample_rate", math.inf))

    def to_pandas(self, predicted: bool = True) -> Any:
        """The signals as a pandas DataFrame indexed by time (needs pandas: the
        ``labcli[pandas]`` extra).

        Vector signals become one column per component (``counts_0``, ``counts_1``); the
        model's prediction on the same time grid is beside them as ``predicted_<name>``
        (unless ``predicted=False``); ``df.attrs["units"]`` holds each column's unit. A
        file of several runs gives one frame indexed by ``(run, t)``.
        """
        try:
            import pandas as pd
        except ImportError:
            raise RunFileError("Run.to_pandas needs pandas: pip install 'labcli[pandas]'") from None
        if self.runs:
            frames = [sub.to_pandas(predicted) for sub in self.runs]
            frames = [f for f in frames if len(f.columns)]
            if not frames:  # a study stored without signals: its metrics, a row per run
                rows = [
                    {
                        k: v
                        for k, v in sub.metrics.items()
                        if v is None or isinstance(v, int | float)
                    }
                    for sub in self.runs
                ]
                return pd.DataFrame(rows).rename_axis("run")
            df = pd.concat(frames, keys=range(len(frames)), names=["run", "t"])
            df.attrs["units"] = frames[0].attrs["units"]
            return df
        if "t" not in self.signals:
            return pd.DataFrame(index=pd.Index([], name="t"))
        columns = flat_columns(self.signals)
        units = {
            name: self.units.get(name, self.units.get(name.rsplit("_", 1)[0], ""))
            for name in columns
        }
        if predicted and "t" in self.predicted:
            tp = np.asarray(self.predicted["t"])
            same = len(tp) == len(columns["t"]) and np.allclose(tp, columns["t"])
            for name, values in flat_columns(self.predicted).items():
                if name != "t" and same:
                    columns[f"predicted_{name}"] = values
                    units[f"predicted_{name}"] = units.get(name, "")
        df = pd.DataFrame(columns).set_index("t")
        df.attrs["units"] = {k: v for k, v in units.items() if k != "t"}
        return df

    def _repr_html_(self) -> str:
        """The run in a Jupyter notebook: what it is, how it ended, its metrics."""
        import html

        from labcli.formatting import fmt

        rows = [
            ("lab", self.lab),
            ("file", str(self.path or "(in memory)")),
            ("status", self.status + (f" ({self.reason})" if self.reason else "")),
            ("runs", str(len(self.runs) or 1)),
        ]
        from labcli.labs.registry import ordered_metrics

        # in the order of the lab's table, by their labels, with their units
        rows += [
            (row.label, fmt(v, row.unit, row.scale))
            for row, v in ordered_metrics(self.metrics, self.lab, self.attrs.get("design"))
            if v is None or isinstance(v, int | float)
        ]
        body = "".join(
            f"<tr><th style='text-align:left'>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
            for k, v in rows
        )
        return f"<table>{body}</table>"

    def plot(self, path: str | Path | None = None) -> Any:
        """Draw the lab's figure of this run (see :mod:`labcli.plotting`)."""
        from labcli.plotting import plot_run

        return plot_run(self, path)


#: bytes kept free for the end of a run (status, reasons, metrics, HDF5's metadata)
RESERVE = 256 * 1024
#: ... and per dataset, for the metadata HDF5 holds in memory until a flush writes it (a
#: Monte Carlo file of 50 stored runs has 700 datasets: a fixed reserve does not do)
DATASET_RESERVE = 4 * 1024
#: what one append may add beyond its samples (a new chunk per dataset, B-tree nodes)
CHUNK_SLACK = 64 * 1024

#: the most samples a stored signal may hold (about 14 hours at 1 kHz)
MAX_SAMPLES = 50_000_000

#: attributes whose JSON must decode to these types
_ATTR_TYPES = {
    "design": dict,
    "params": dict,
    "settings": dict,
    "controller": dict,
    "reference": (dict, list),
    "predicted_metrics": (dict, type(None)),
    "predicted_limited_metrics": (dict, type(None)),
    "predicted_rig_metrics": (dict, type(None)),
}


def _check_attrs(attrs: dict[str, Any], path: Path, where: str) -> None:
    for key, kind in _ATTR_TYPES.items():
        if key in attrs and not isinstance(attrs[key], kind):
            raise RunFileError(
                f"{path}: attribute {key!r} of {where} is not a "
                f"{'table' if kind is dict else 'table or list'} ({type(attrs[key]).__name__})"
            )


def _signal_sets(group: Any, path: Path) -> dict[str, Any]:
    """The signal datasets of a group, each checked before anything is read."""
    import h5py

    sig = group["signals"]
    if not isinstance(sig, h5py.Group):
        raise RunFileError(f"{path}: {sig.name} is not a group of signals (a {type(sig).__name__})")
    sets = {}
    for name in sig:
        link = sig.get(name, getlink=True)
        if isinstance(link, h5py.ExternalLink | h5py.SoftLink):
            raise RunFileError(
                f"{path}: {sig.name}/{name} is a link, not data; a run file holds its own samples"
            )
        ds = sig[name]
        if not isinstance(ds, h5py.Dataset):
            raise RunFileError(f"{path}: {sig.name}/{name} is not a dataset")
        kinds = "fiu" if name == "counts" else "f"  # raw counts may be integers
        if ds.ndim < 1 or ds.dtype.kind not in kinds:
            raise RunFileError(
                f"{path}: {sig.name}/{name} holds {ds.dtype} values of shape {ds.shape}; a "
                "signal holds floating-point numbers, one row per sample"
            )
        if ds.shape[0] > MAX_SAMPLES or ds.size > 8 * MAX_SAMPLES:
            raise RunFileError(
                f"{path}: {sig.name}/{name} claims {ds.shape[0]:,} samples, more than a run "
                f"can hold ({MAX_SAMPLES:,})"
            )
        sets[name] = ds
    return sets


def _read_group(
    group: Any,
    path: Path,
    attrs: dict[str, Any],
    load_signals: bool | Iterable[str],
    lazy: bool = False,
) -> Run:
    signals: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    predicted: dict[str, np.ndarray] = {}
    wanted = None if isinstance(load_signals, bool) else set(load_signals)
    where = group.name
    _check_attrs(attrs, path, where)
    if "signals" in group:
        sets = _signal_sets(group, path)
        lengths = {name: ds.shape[0] for name, ds in sets.items() if ds.shape[0] > 0}
        n = lengths.get("t", 0)
        if str(attrs.get("status")) != "complete" and lengths:
            # a run that stopped early (killed, a full disk): each dataset grew on its own,
            # so the last block may have reached some of them only
            n = min(lengths.values())
        else:
            wrong = {k: v for k, v in lengths.items() if v != n}
            if wrong:
                name, m = next(iter(wrong.items()))
                raise RunFileError(
                    f"{path}: {where.rstrip('/')}/signals/{name} has {m} samples but the "
                    f"time axis t has {n}"
                )
        for name, ds in sets.items():
            units[name] = str(ds.attrs.get("unit", ""))
            if ds.shape[0] == 0 and name != "t":
                continue  # not recorded (an imported run holds only what it was given)
            if load_signals is True or (wanted is not None and name in wanted):
                signals[name] = Window(ds, 0, n) if lazy else ds[:n]
        t = signals.get("t")
        if t is not None and len(t) > 1:
            at = first_not_increasing(t)
            if at is not None:
                raise RunFileError(
                    f"{path}: the time axis {where.rstrip('/')}/signals/t does not increase "
                    f"at sample {at}"
                )
    limited: dict[str, np.ndarray] = {}
    rig: dict[str, np.ndarray] = {}
    import h5py

    for name in ("predicted", "predicted_limited", "predicted_rig", "metrics"):
        if name in group and not isinstance(group[name], h5py.Group):
            raise RunFileError(f"{path}: {group[name].name} is not a group")
    if load_signals is True:
        if "predicted" in group:
            predicted = {name: ds[()] for name, ds in group["predicted"].items()}
        if "predicted_limited" in group:
            limited = {name: ds[()] for name, ds in group["predicted_limited"].items()}
        if "predicted_rig" in group:
            rig = {name: ds[()] for name, ds in group["predicted_rig"].items()}
    metrics = _read_attrs(group["metrics"], path) if "metrics" in group else {}
    metrics = {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in metrics.items()}
    return Run(
        path,
        attrs,
        signals,
        predicted,
        metrics,
        units,
        predicted_limited=limited,
        predicted_rig=rig,
    )


def read_run(
    path: str | Path,
    load_signals: bool | Iterable[str] | Callable[[dict[str, Any]], bool | Iterable[str]] = True,
    lazy: bool = False,
) -> Run:
    """Read a run file (format 1), refusing a newer major version.

    Parameters
    ----------
    path
        The ``.h5`` file.
    load_signals
        True reads everything; False only metadata and metrics (fast browsing); a list
        of names reads only those signals (fast reanalysis); a function of the file's
        root attributes gives one of those (the signals its lab reads, with the file
        opened once).
    lazy
        The signals stay in the file, read by slices (:class:`labcli.records.Window`),
        and the file stays open until the run's :meth:`Run.close`: a long run is
        analysed without loading it.

    Raises
    ------
    RunFileError
        Not a run file, damaged, or written by a newer labcli.
    """
    path = Path(path)
    f = open_run_file(path)
    try:
        attrs = _read_attrs(f, path)
        if attrs.get("format") != FORMAT_NAME:
            raise InputFileError(f"{path}: an HDF5 file, but not a labcli run")
        version = str(attrs.get("format_version", ""))
        try:
            major = int(version.split(".")[0])
        except ValueError:
            raise RunFileError(f"{path}: unreadable run format version {version!r}") from None
        if major > FORMAT_MAJOR:
            raise RunFileError(
                f"{path}: written in run format {version} by a newer labcli; this labcli "
                f"{__version__} reads formats 1 to {FORMAT_MAJOR}: upgrade labcli "
                "(pip install -U labcli)"
            )
        if callable(load_signals):
            load_signals = load_signals(attrs)
        try:
            run = _read_group(f, path, attrs, load_signals, lazy)
            if "runs" in f:
                import h5py

                if not isinstance(f["runs"], h5py.Group):
                    raise RunFileError(f"{path}: /runs is not a group of stored runs")
                keys = list(f["runs"])
                odd = [k for k in keys if not k.isdigit()]
                if odd:
                    raise RunFileError(
                        f"{path}: /runs/{odd[0]} is not a stored run (they are numbered)"
                    )
                for key in sorted(keys, key=int):
                    group = f["runs"][key]
                    sub_attrs = {**attrs, **_read_attrs(group, path)}
                    run.runs.append(_read_group(group, path, sub_attrs, load_signals, lazy))
        except (
            AttributeError,
            KeyError,
            OSError,
            RecursionError,
            RuntimeError,
            ValueError,
            TypeError,
        ) as exc:
            raise RunFileError(f"{path}: damaged run file ({type(exc).__name__}: {exc})") from None
        if lazy:
            run.source, f = f, None  # the signals are read from it until run.close()
        return run
    finally:
        if f is not None:
            f.close()


def flat_columns(signals: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Signals as 1-D columns: ``counts`` becomes ``counts_0``, ``counts_1``, ..."""
    out: dict[str, np.ndarray] = {}
    for name, values in signals.items():
        values = np.asarray(values)
        if values.ndim == 1:
            out[name] = values
        else:
            for j in range(values.shape[1]):
                out[f"{name}_{j}"] = values[:, j]
    return out


def _write_table(f: Any, name: str, per_run: list[Mapping[str, Any]]) -> None:
    """The per-run metrics as one compound dataset ``/<name>``, a row per run: the
    numeric and true/false metrics as columns (NaN where a run has none), and the text
    ones (e.g. a swing-up's ``outcome``) as strings. pandas reads it as
    ``pd.DataFrame(f[name][()])``."""
    import h5py

    columns: list[str] = []
    texts: list[str] = []
    for m in per_run:
        for k, v in m.items():
            if isinstance(v, int | float | bool | np.number | None) and k not in columns:
                columns.append(k)
            elif isinstance(v, str) and k not in texts:
                texts.append(k)
    texts = [k for k in texts if k not in columns]
    dtype = (
        [("run", "i4")] + [(k, "f8") for k in columns] + [(k, h5py.string_dtype()) for k in texts]
    )
    rows = np.zeros(len(per_run), dtype=dtype)
    rows["run"] = np.arange(len(per_run))
    for k in columns:
        rows[k] = [
            float(m[k]) if isinstance(m.get(k), int | float | bool | np.number) else np.nan
            for m in per_run
        ]
    for k in texts:
        rows[k] = [m[k] if isinstance(m.get(k), str) else "" for m in per_run]
    ds = f.create_dataset(name, data=rows)
    ds.attrs["description"] = "the metrics of each stored run, a row per run (NaN: none)"


def timing_note(attrs: Mapping[str, Any]) -> str | None:
    """The one line a paced run's ``timing`` has when its timing was not clean (it acted
    on fewer than 95 % of its ticks, or on a sample older than ``--max-lag``), else
    None (a clean run, or one the simulator made at full speed)."""
    timing = attrs.get("timing")
    if isinstance(timing, Mapping) and timing.get("timing_ok") is False:
        return str(timing.get("timing_note") or "timing not clean")
    return None
