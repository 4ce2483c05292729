"""Figures of runs, drawn with matplotlib (imported only when a figure is asked for).

Plotting is a thin layer over a :class:`~labcli.storage.Run`: it reads signals and
metrics and draws; it computes nothing the analysis does not already hold.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from labcli.storage import Run


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: more stored runs than this are drawn as a family in a colour map, with a colour bar
FAMILY = 8


def family(runs: list[Run]) -> tuple[list[Any], str | None, list[float]]:
    """Colours for overlaid runs: one per run; for a family (a sweep, a Monte Carlo) a
    colour map over the setting that varies. Returns the colours, the setting's name
    (None: the run's index) and its values."""
    import matplotlib

    settings = [r.attrs.get("settings") or {} for r in runs]
    key = next(
        (
            k
            for k, v in settings[0].items()
            if isinstance(v, int | float) and not isinstance(v, bool)
        ),
        None,
    )
    values = [float(s.get(key, i)) if key else float(i) for i, s in enumerate(settings)]
    if len(runs) <= FAMILY:
        return [f"C{i % 10}" for i in range(len(runs))], key, values
    lo, hi = min(values), max(values)
    cmap = matplotlib.colormaps["viridis"]
    return [cmap((v - lo) / (hi - lo) if hi > lo else 0.5) for v in values], key, values


def colour_bar(fig: Any, ax: Any, key: str | None, values: list[float]) -> None:
    """The colour bar of a family drawn with :func:`family`."""
    import matplotlib

    norm = matplotlib.colors.Normalize(min(values), max(values))
    mappable = matplotlib.cm.ScalarMappable(norm=norm, cmap="viridis")
    fig.set_layout_engine("constrained")  # room for the bar beside every axis
    fig.colorbar(mappable, ax=ax, label=key or "run")


def design_label(run: Run) -> str:
    """``K = 16.2``: what a run's design is, for a legend."""
    settings = run.attrs.get("settings") or {}
    if settings:
        return ", ".join(f"{k} = {v:g}" for k, v in settings.items() if isinstance(v, int | float))
    design = run.attrs.get("design") or {}
    for key in ("K", "Kd", "law"):
        if key in design and not isinstance(design[key], list | dict):
            value = design[key]
            return f"{key} = {value:g}" if isinstance(value, int | float) else f"{key} = {value}"
    return str(run.attrs.get("label") or _stem(run))


def plot_step(run: Run, ax_x: Any, ax_u: Any, label: str = "", colour: str | None = None) -> None:
    """Step response: reference, measured and predicted position, 10/90 % and the
    overshoot band, and the voltage."""
    s, p, m = run.signals, run.predicted, run.metrics
    tag = f" {label}" if label else ""
    measured, predicted = colour or "tab:blue", colour or "tab:orange"
    if "ref" in s and len(s["ref"]) and colour is None:
        ax_x.plot(s["t"], s["ref"], "k--", lw=1, label="reference")
    if "t" in p and "x" in p:
        ax_x.plot(
            p["t"],
            p["x"],
            color=predicted,
            lw=1.0,
            ls="--" if colour else "-",
            label=None if colour else f"predicted{tag}",
        )
    ax_x.plot(s["t"], s["x"], color=measured, lw=1.2, label=label if colour else f"measured{tag}")
    final = m.get("final_value")
    if isinstance(final, float) and final and colour is None:
        y0 = float(s["x"][0]) if len(s["x"]) else 0.0
        amp = final - y0
        for frac in (0.1, 0.9):
            ax_x.axhline(y0 + frac * amp, color="0.7", lw=0.6, ls=":")
        ax_x.axhspan(
            final - 0.02 * abs(amp),
            final + 0.02 * abs(amp),
            color="tab:green",
            alpha=0.12,
            label="2 % band",
        )
    if "u" in s:
        ax_u.plot(s["t"], s["u"], color=measured, lw=1)
    if "u" in p and "t" in p and colour is None:
        ax_u.plot(p["t"], p["u"], color=predicted, lw=1)
    ax_x.set_ylabel("x [m]")
    ax_u.set_ylabel("u [V]")
    ax_u.set_xlabel("t [s]")
    if ax_x.get_legend_handles_labels()[0]:
        ax_x.legend(loc="lower right", fontsize=8)
    ax_x.grid(alpha=0.3)
    ax_u.grid(alpha=0.3)


def _sine_axes(runs: list[Run], axes: Any) -> None:
    """Reference, response and the fitted sinusoids (tune-pd sine, place-poles sine)."""
    import numpy as np

    from labcli.analysis import fit_sine

    ax_x, ax_u = axes
    for sub in runs:
        s = sub.signals
        ax_x.plot(s["t"], s["ref"], "k--", lw=0.8)
        (line,) = ax_x.plot(s["t"], s["x"], lw=1.1, label=f"x ({sub.attrs.get('label') or 'run'})")
        omega = _omega(sub)
        if omega:
            # the fit the analysis made: over whole periods after the same transient
            design = sub.attrs.get("design") or {}
            transient = float(design.get("transient", min(4.0, float(s["t"][-1]) / 3)))
            for sig, style in (("x", "-"), ("ref", ":")):
                fit = fit_sine(s["t"], s[sig], float(omega), transient)
                if fit is not None:
                    tt = s["t"][s["t"] >= transient]
                    ax_x.plot(
                        tt,
                        fit.amplitude * np.sin(float(omega) * tt + fit.phase) + fit.offset,
                        style,
                        color=line.get_color(),
                        lw=2,
                        alpha=0.35,
                    )
        ax_u.plot(s["t"], s["u"], lw=0.8, color=line.get_color())
    ax_x.set_ylabel("x, ref [m]  (fits shaded)")
    ax_u.set_ylabel("u [V]")


def _omega(run: Run) -> float | None:
    """The frequency of a run's sine reference [rad/s], wherever the lab stored it."""
    settings = run.attrs.get("settings") or {}
    if settings.get("omega"):
        return float(settings["omega"])
    ref = run.attrs.get("reference")
    if isinstance(ref, list) and len(ref) == 1:
        ref = ref[0]
    if isinstance(ref, dict) and ref.get("omega"):
        return float(ref["omega"])
    return None


def _balance_axes(runs: list[Run], axes: Any, observer: bool) -> None:
    """Cart, angle and voltage; with the observer, estimates against the measured states
    and the numerical derivatives."""
    ax = axes
    for sub in runs:
        s = sub.signals
        lab = sub.attrs.get("label") or _stem(sub)
        ax[0].plot(s["t"], s["x"], lw=1, label=f"x {lab}")
        ax[1].plot(s["t"], s["theta"], lw=1, label=f"theta {lab}")
        if observer and "x_hat" in s:
            ax[0].plot(s["t"], s["x_hat"][:, 0], "--", lw=0.8, label="x_hat")
            ax[1].plot(s["t"], s["x_hat"][:, 2], "--", lw=0.8, label="theta_hat")
            ax[2].plot(s["t"], s["thetadot_est"], lw=0.6, alpha=0.6, label="derivative")
            ax[2].plot(s["t"], s["x_hat"][:, 3], lw=1.0, label="observer")
            ax[2].set_ylabel("thetadot [rad/s]")
        else:
            ax[2].plot(s["t"], s["u"], lw=0.8)
            ax[2].set_ylabel("u [V]")
    ax[0].set_ylabel("x [m]")
    ax[1].set_ylabel("theta [rad]")
    for a in ax:
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper right", fontsize=7)


def _swingup_axes(runs: list[Run], axes: Any) -> None:
    """Angle, energy, mode and voltage."""
    colours, _, _ = family(runs)
    for sub, colour in zip(runs, colours, strict=True):
        s = sub.signals
        axes[0].plot(s["t"], s["theta"], lw=1, color=colour)
        if "energy" in s:
            axes[1].plot(s["t"], s["energy"], lw=1, color=colour)
        axes[2].step(s["t"], s["mode"], where="post", lw=1, color=colour)
        axes[3].plot(s["t"], s["u"], lw=0.6, color=colour)
    for a, name in zip(
        axes, ("theta [rad]", "energy [J]", "mode (1 balance)", "u [V]"), strict=True
    ):
        a.set_ylabel(name)


def study_figure(runs: list[Run]) -> Any:
    """A study stored without signals (a Monte Carlo): each run's catch time, green when
    it caught and stayed balanced, red when not."""
    import numpy as np

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    subs = _subs(runs)
    t = np.array([s.metrics.get("catch_time") or np.nan for s in subs], dtype=float)
    ok = np.array([bool(s.metrics.get("balanced")) for s in subs])
    idx = np.arange(len(subs))
    ax.scatter(idx[ok], t[ok], color="tab:green", label=f"balanced ({ok.sum()})", s=18)
    failed = ~ok
    y = np.where(np.isnan(t), 0.0, t)
    ax.scatter(idx[failed], y[failed], color="tab:red", marker="x", label=f"not ({failed.sum()})")
    ax.set_xlabel("run")
    ax.set_ylabel("catch time [s] (0: never caught)")
    ax.legend(fontsize=8)
    return fig


def _calibration_axes(runs: list[Run], axes: Any) -> None:
    for sub in runs:
        for trial in sub.runs or [sub]:
            s = trial.signals
            axes[0].plot(s["t"], s["counts"][:, 0], lw=1, label=f"cart {trial.attrs.get('label')}")
            axes[1].plot(
                s["t"], s["counts"][:, 1], lw=1, label=f"pendulum {trial.attrs.get('label')}"
            )
    axes[0].set_ylabel("cart counts")
    axes[1].set_ylabel("pendulum counts")
    axes[0].legend(fontsize=7)


def _new(rows: int, height: float, ratios: list[int] | None = None) -> tuple[Any, Any]:
    plt = _pyplot()
    kw = {"gridspec_kw": {"height_ratios": ratios}} if ratios else {}
    return plt.subplots(rows, 1, sharex=True, figsize=(8, height), **kw)


def _subs(runs: list[Run]) -> list[Run]:
    return [sub for run in runs for sub in (run.runs or [run])]


def step_figure(runs: list[Run]) -> Any:
    """Step responses (measured and predicted) over the voltage. One run in full (the
    levels, the band); several overlaid in a colour each, labelled by their design, the
    predictions dashed; a family of many in a colour map with a colour bar."""
    fig, axes = _new(2, 6, [3, 1])
    subs = _subs(runs)
    if len(subs) == 1:
        plot_step(subs[0], axes[0], axes[1])
        return fig
    colours, key, values = family(subs)
    for sub, colour in zip(subs, colours, strict=True):
        label = design_label(sub) if len(subs) <= FAMILY else None
        plot_step(sub, axes[0], axes[1], label=label or "", colour=colour)
    if len(subs) > FAMILY:
        colour_bar(fig, axes.tolist(), key, values)
    return fig


def sine_figure(runs: list[Run]) -> Any:
    """A sine reference, the response and the fitted sinusoids, over the voltage."""
    fig, axes = _new(2, 6, [3, 1])
    _sine_axes(_subs(runs), axes)
    return fig


def tracking_figure(runs: list[Run]) -> Any:
    """A reference (pulse, triangle, ...) and the response, over the voltage."""
    fig, axes = _new(2, 6, [3, 1])
    for sub in _subs(runs):
        s = sub.signals
        axes[0].plot(s["t"], s["ref"], "k--", lw=0.8)
        (line,) = axes[0].plot(
            s["t"], s["x"], lw=1.1, label=f"x ({sub.attrs.get('label') or _stem(sub)})"
        )
        axes[1].plot(s["t"], s["u"], lw=0.8, color=line.get_color())
    axes[0].set_ylabel("x, ref [m]")
    axes[1].set_ylabel("u [V]")
    axes[0].legend(loc="upper right", fontsize=8)
    return fig


def balance_figure(runs: list[Run], observer: bool = False) -> Any:
    """Cart, angle and voltage (with the observer: estimates and both velocities)."""
    fig, axes = _new(3, 7)
    _balance_axes(_subs(runs), axes, observer=observer)
    return fig


def swingup_figure(runs: list[Run]) -> Any:
    """Angle, energy, mode and voltage of each swing-up."""
    fig, axes = _new(4, 8)
    _swingup_axes(_subs(runs), axes)
    return fig


def calibration_figure(runs: list[Run]) -> Any:
    """Both encoders' counts in each trial."""
    fig, axes = _new(2, 5)
    _calibration_axes(runs, axes)
    return fig


def _stem(run: Run) -> str:
    return Path(run.path).stem if run.path else "run"


def plot_runs(runs: list[Run], path: str | Path | None = None) -> Any:
    """Each lab's own figure; several runs (or stored runs) are overlaid. Returns it."""
    from labcli.labs.registry import get_lab

    plt = _pyplot()
    lab = runs[0].lab
    fig = get_lab(lab, "lab").figure(runs)
    axes = [a for a in fig.axes if a.get_label() != "<colorbar>"]
    for a in axes:
        a.grid(alpha=0.3)
    if not axes[-1].get_xlabel():
        axes[-1].set_xlabel("t [s]")
    names = ", ".join(_stem(r) for r in runs[:3]) + (" ..." if len(runs) > 3 else "")
    fig.axes[0].set_title(f"{lab}: {names}")
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


def plot_run(run: Run, path: str | Path | None = None) -> Any:
    """The lab's figure of one run; saved to ``path`` when given. Returns the figure."""
    return plot_runs([run], path)


def plot_file(run_path: str | Path, out: str | Path) -> Path:
    """Read a run file and save its figure to ``out``."""
    from labcli.storage import read_run

    plot_run(read_run(run_path), out)
    return Path(out)


def root_locus(
    poles: Any,
    gains: Any,
    path: str | Path,
    zeta_min: float | None = None,
    omega_n_min: float | None = None,
    title: str = "root locus",
    marked: Any = None,
) -> Path:
    """Closed-loop poles over a gain grid, with the region the limits allow shaded.

    ``poles`` is ``(gains, order)``; the allowed region is zeta >= zeta_min (a sector
    about the negative real axis) and omega_n >= omega_n_min (outside a circle).
    ``marked`` are the poles of the chosen design.
    """
    import numpy as np

    plt = _pyplot()
    poles = np.asarray(poles)
    fig, ax = plt.subplots(figsize=(7, 6))
    reach = max(float(np.abs(poles[np.isfinite(poles)]).max(initial=1.0)) * 0.6, 5.0)
    if omega_n_min is not None:
        reach = max(reach, 1.6 * omega_n_min)
    xs = np.linspace(-reach, 0, 400)
    ys = np.linspace(-reach, reach, 400)
    X, Y = np.meshgrid(xs, ys)
    S = X + 1j * Y
    allowed = np.ones_like(X, dtype=bool)
    if zeta_min is not None:
        allowed &= -X >= zeta_min * np.abs(S)
    if omega_n_min is not None:
        allowed &= np.abs(S) >= omega_n_min
    ax.contourf(X, Y, allowed.astype(float), levels=[0.5, 1.5], colors=["tab:green"], alpha=0.15)
    ax.plot([], [], color="tab:green", alpha=0.3, lw=8, label="allowed by the limits")
    order = poles.shape[1]
    for j in range(order):
        ax.plot(poles[:, j].real, poles[:, j].imag, ".", ms=2, color=f"C{j}")
    ax.plot(poles[0].real, poles[0].imag, "x", color="k", label=f"gain {gains[0]:g}")
    ax.plot(poles[-1].real, poles[-1].imag, "s", mfc="none", color="k", label=f"gain {gains[-1]:g}")
    if marked is not None:
        m = np.asarray(marked)
        ax.plot(m.real, m.imag, "o", ms=9, mfc="none", color="tab:red", label="design")
    ax.axhline(0, color="0.5", lw=0.5)
    ax.axvline(0, color="0.5", lw=0.5)
    ax.set_xlim(-reach, reach * 0.1)
    ax.set_ylim(-reach, reach)
    ax.set_xlabel("Re s [1/s]")
    ax.set_ylabel("Im s [1/s]")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
