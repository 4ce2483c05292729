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
    """``K = 16.2``: what a run's design is, for a legend (the setting a sweep varies, or
    the lab's title of its design)."""
    settings = run.attrs.get("settings") or {}
    numbers = {k: v for k, v in settings.items() if isinstance(v, int | float)}
    if numbers:
        return ", ".join(f"{k} = {v:g}" for k, v in numbers.items())
    title = design_title(run)
    return title or str(run.attrs.get("label") or _stem(run))


def design_title(run: Run) -> str:
    """The design of a run in a few words with units (``K = 16.2 V/m``), as its lab
    titles it; empty when the lab is unknown."""
    from labcli.labs.registry import find_lab

    lab = find_lab(run.lab)
    return lab.title_of(run.attrs.get("design") or {}) if lab is not None else ""


def vmax_of(run: Run) -> float | None:
    """The voltage limit the run was made with [V] (None: not recorded)."""
    vmax = ((run.attrs.get("params") or {}).get("rig") or {}).get("vmax")
    return float(vmax) if isinstance(vmax, int | float) else None


def track_limit_of(run: Run) -> float | None:
    """The software track limit the run was made with [m] (None: not recorded)."""
    limit = ((run.attrs.get("params") or {}).get("rig") or {}).get("track_limit")
    return float(limit) if isinstance(limit, int | float) else None


def voltage_limit(ax: Any, run: Run) -> None:
    """The ±vmax lines on a voltage axis, labelled."""
    vmax = vmax_of(run)
    if vmax is None:
        return
    edge_lines(ax, (vmax, -vmax), f" ±{vmax:g} V", "tab:red")


def edge_lines(ax: Any, levels: Any, label: str, colour: str, lw: float = 0.8) -> None:
    """Dotted horizontal lines at ``levels``, labelled once at the axis' right edge
    (outside the plot, where the layout keeps room for it)."""
    for v in levels:
        ax.axhline(v, color=colour, lw=lw, ls=":")
    ax.text(
        1.0,
        levels[0],
        label,
        transform=ax.get_yaxis_transform(),
        color=colour,
        fontsize=7,
        va="center",
        ha="left",
        clip_on=False,
    )


def _fit_voltage_axis(ax: Any, run: Run) -> None:
    """Keep the voltage axis to about ±1.6 vmax when the linear model asks for far more
    (a PD's first instant), and say how much it asks for."""
    import numpy as np

    vmax = vmax_of(run)
    u = run.predicted.get("u")
    if vmax is None or u is None or not len(u):
        return
    peak = float(np.nanmax(np.abs(u)))
    if peak > 1.6 * vmax:
        ax.set_ylim(-1.6 * vmax, 1.6 * vmax)
        ax.text(
            0.01,
            0.95,
            f"the model asks for up to {peak:.3g} V",
            transform=ax.transAxes,
            fontsize=7,
            va="top",
            color="tab:orange",
        )


def _crossing(t: Any, y: Any, level: float, rising: bool) -> float | None:
    """The first time ``y`` reaches ``level`` (linear interpolation), or None."""
    import numpy as np

    beyond = (y >= level) if rising else (y <= level)
    idx = np.flatnonzero(beyond)
    if not len(idx):
        return None
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    y0, y1 = float(y[i - 1]), float(y[i])
    frac = (level - y0) / (y1 - y0) if y1 != y0 else 0.0
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def step_markers(ax: Any, t: Any, y: Any, m: dict[str, Any], colour: str = "k") -> None:
    """MATLAB's ``stepinfo`` drawn on a step response: the 10 % and 90 % levels
    (labelled), the rise between them, the 2 % band around the final value and the
    settling time, and the peak with its overshoot. ``m`` holds the metrics of ``y``."""
    import numpy as np

    final = m.get("final_value")
    if not isinstance(final, int | float) or not len(y) or not m.get("settled", True):
        return
    y0 = float(y[0])
    amp = float(final) - y0
    if amp == 0:
        return
    rising = amp > 0
    levels = {frac: y0 + frac * amp for frac in (0.1, 0.9)}
    for frac, level in levels.items():
        edge_lines(ax, (level,), f" {frac:.0%}", "0.45", lw=0.6)
    band = 0.02 * abs(amp)
    ax.axhspan(final - band, final + band, color="tab:green", alpha=0.12, label="2 % band")
    t10, t90 = (_crossing(t, np.asarray(y), levels[f], rising) for f in (0.1, 0.9))
    rise = m.get("rise_time")
    if t10 is not None and t90 is not None and isinstance(rise, float):
        ax.plot([t10, t90], [levels[0.1], levels[0.9]], "o", color=colour, ms=4, mfc="white")
        ax.annotate(
            f"tr = {rise:.3g} s",
            (t90, levels[0.9]),
            xytext=(8, -14 if rising else 14),
            textcoords="offset points",
            fontsize=8,
        )
    ts = m.get("settling_time")
    if isinstance(ts, float) and np.isfinite(ts):
        ax.axvline(ts, color="tab:green", lw=0.8, ls="--")
        ax.annotate(
            f"ts = {ts:.3g} s",
            (ts, final - band if rising else final + band),
            xytext=(4, -16 if rising else 10),
            textcoords="offset points",
            fontsize=8,
            color="tab:green",
        )
    peak, tp, os_ = m.get("peak"), m.get("peak_time"), m.get("overshoot")
    if isinstance(peak, float) and isinstance(tp, float) and isinstance(os_, float):
        ax.plot([tp], [peak], "v" if rising else "^", color=colour, ms=6)
        ax.annotate(
            f"Mp = {os_:.3g} %",
            (tp, peak),
            xytext=(8, -12 if rising else 4),
            textcoords="offset points",
            fontsize=8,
        )


def plot_step(run: Run, ax_x: Any, ax_u: Any, label: str = "", colour: str | None = None) -> None:
    """Step response: reference, measured, and both predictions (the linear model, and
    the limited one: the loop on the ideal rig with the voltage limit), over the voltage.

    Alone (``colour`` None) it is drawn in full: ``stepinfo``'s markers on the measured
    response (on the prediction when nothing was measured: the pre-lab figure) and the
    ±vmax limit. In an overlay it is one colour, its predictions dashed, one legend
    entry (``label``).
    """
    s, p, q = run.signals, run.predicted, run.predicted_limited
    measured = "t" in s and "x" in s and len(s["t"]) > 0
    alone = colour is None
    ref = s.get("ref") if measured else p.get("ref")
    t_ref = s.get("t") if measured else p.get("t")
    if alone and ref is not None and t_ref is not None and len(ref):
        ax_x.plot(t_ref, ref, "k--", lw=1, label="reference")
    if "t" in p and "x" in p:
        ax_x.plot(
            p["t"],
            p["x"],
            color=colour or "tab:orange",
            lw=1.0,
            ls="--" if not alone else "-",
            label="predicted (model)" if alone else (None if measured else label or None),
        )
        if "u" in p and alone:
            ax_u.plot(p["t"], p["u"], color="tab:orange", lw=0.9)
    if "t" in q and "x" in q and alone:
        vmax = vmax_of(run)
        limit = f"±{vmax:g} V" if vmax else "the voltage limit"
        ax_x.plot(q["t"], q["x"], color="tab:purple", lw=1.0, ls="-.", label=f"predicted ({limit})")
        if "u" in q:
            ax_u.plot(q["t"], q["u"], color="tab:purple", lw=0.9, ls="-.")
    if measured:
        ax_x.plot(
            s["t"],
            s["x"],
            color=colour or "tab:blue",
            lw=1.2,
            label=label if not alone else "measured",
        )
        if "u" in s:
            ax_u.plot(s["t"], s["u"], color=colour or "tab:blue", lw=1)
    if alone:
        if measured:
            step_markers(ax_x, s["t"], s["x"], run.metrics, "tab:blue")
        elif "t" in p and "x" in p:
            metrics = run.attrs.get("predicted_metrics") or {}
            step_markers(ax_x, p["t"], p["x"], metrics, "tab:orange")
        voltage_limit(ax_u, run)
        _fit_voltage_axis(ax_u, run)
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
    """Cart (with its reference), angle and voltage (with the ±vmax limit), and the
    prediction dashed where the lab made one of the run; with the observer, estimates
    against the measured states and the two velocity estimates."""
    ax = axes
    alone = len(runs) == 1
    for sub in runs:
        s, p = sub.signals, sub.predicted
        lab = sub.attrs.get("label") or _stem(sub)
        (line,) = ax[0].plot(s["t"], s["x"], lw=1, label="x" if alone else f"x {lab}")
        colour = line.get_color()
        ax[1].plot(s["t"], s["theta"], lw=1, color=colour, label="theta" if alone else lab)
        if "ref" in s and len(s["ref"]) and abs(s["ref"]).max() > 0:
            ax[0].plot(s["t"], s["ref"], "k--", lw=0.8, label="reference" if alone else None)
        if alone and "t" in p:
            for i, name in enumerate(("x", "theta")):
                if name in p:
                    ax[i].plot(
                        p["t"],
                        p[name],
                        color="tab:orange",
                        lw=1,
                        ls="--",
                        label="predicted (linear model)",
                    )
        if observer and "x_hat" in s:
            ax[0].plot(s["t"], s["x_hat"][:, 0], "--", lw=0.8, label="x_hat")
            ax[1].plot(s["t"], s["x_hat"][:, 2], "--", lw=0.8, label="theta_hat")
            ax[2].plot(s["t"], s["thetadot_est"], lw=0.6, alpha=0.6, label="derivative")
            ax[2].plot(s["t"], s["x_hat"][:, 3], lw=1.0, label="observer")
            ax[2].set_ylabel("thetadot [rad/s]")
        else:
            ax[2].plot(s["t"], s["u"], lw=0.8, color=colour)
            if alone and "t" in p and "u" in p:
                ax[2].plot(p["t"], p["u"], color="tab:orange", lw=0.9, ls="--")
            ax[2].set_ylabel("u [V]")
    if not (observer and "x_hat" in runs[0].signals):
        voltage_limit(ax[2], runs[0])
    ax[0].set_ylabel("x [m]")
    ax[1].set_ylabel("theta [rad]")
    for a in ax:
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper right", fontsize=7)


def _swingup_axes(runs: list[Run], axes: Any) -> None:
    """Angle, energy, mode, cart position (with the track limits) and voltage; an
    aborted run says why on its cart panel."""
    colours, _, _ = family(runs)
    for sub, colour in zip(runs, colours, strict=True):
        s = sub.signals
        axes[0].plot(s["t"], s["theta"], lw=1, color=colour)
        if "energy" in s:
            axes[1].plot(s["t"], s["energy"], lw=1, color=colour)
        axes[2].step(s["t"], s["mode"], where="post", lw=1, color=colour)
        axes[3].plot(s["t"], s["x"], lw=1, color=colour)
        axes[4].plot(s["t"], s["u"], lw=0.6, color=colour)
        if sub.status == "aborted" and sub.reason and len(s["t"]):
            axes[3].plot([s["t"][-1]], [s["x"][-1]], "X", color="tab:red", ms=8)
            if len(runs) == 1:
                axes[3].annotate(
                    f"stopped: {sub.reason}",
                    (s["t"][-1], s["x"][-1]),
                    xytext=(-8, 8),
                    textcoords="offset points",
                    ha="right",
                    fontsize=8,
                    color="tab:red",
                )
    limit = track_limit_of(runs[0])
    if limit is not None:
        edge_lines(axes[3], (limit, -limit), f" ±{limit:g} m track limit", "tab:red")
        axes[3].set_ylim(-1.25 * limit, 1.25 * limit)
    voltage_limit(axes[4], runs[0])
    for a, name in zip(
        axes,
        ("theta [rad]", "energy [J]", "mode (1 balance)", "x [m]", "u [V]"),
        strict=True,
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


def _calibration_axes(runs: list[Run], ax: Any) -> None:
    """The calibrated channel's counts in each trial."""
    channel = (runs[0].attrs.get("design") or {}).get("channel", "cart")
    column = 0 if channel == "cart" else 1
    for sub in runs:
        for trial in sub.runs or [sub]:
            s = trial.signals
            ax.plot(s["t"], s["counts"][:, column], lw=1, label=str(trial.attrs.get("label")))
    ax.set_ylabel(f"{channel} encoder [counts]")
    ax.legend(fontsize=7)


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
    voltage_limit(axes[1], subs[0])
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
    """Angle, energy, mode, cart position and voltage of each swing-up; a family of
    many (a Monte Carlo kept with its signals) in a colour map with a colour bar."""
    fig, axes = _new(5, 9.5)
    subs = _subs(runs)
    _swingup_axes(subs, axes)
    if len(subs) > FAMILY:
        _, key, values = family(subs)
        colour_bar(fig, axes.tolist(), key, values)
    return fig


def calibration_figure(runs: list[Run]) -> Any:
    """The calibrated encoder's counts in each trial."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    _calibration_axes(runs, ax)
    return fig


def is_preview(run: Run) -> bool:
    """True for the prediction of a run that was not made (``--no-run``)."""
    return run.path is None and not run.signals and not run.runs


#: how the pre-lab figure names the predicted signals (name: axis label)
PREDICTED_AXES = {
    "x": "x [m]",
    "theta": "theta [rad]",
    "u": "u [V]",
    "estimation_error": "estimation error [SI]",
}


def prediction_figure(runs: list[Run]) -> Any:
    """The pre-lab figure of a lab without a figure of its own for it: each predicted
    signal over time (the limited prediction dash-dotted beside the linear one), the
    reference, and the ±vmax limit on u."""
    run = runs[0]
    p, q = run.predicted, run.predicted_limited
    names = [n for n in PREDICTED_AXES if n in p]
    if not names or "t" not in p:
        raise ValueError(f"{run.lab} predicts no signals to draw before a run")
    fig, axes = _new(len(names), 2.3 * len(names) + 1.2)
    axes = list(axes) if len(names) > 1 else [axes]
    for ax, name in zip(axes, names, strict=True):
        values = p[name]
        if values.ndim == 2:  # one line per state
            for j, state in enumerate(("x", "xdot", "theta", "thetadot")[: values.shape[1]]):
                ax.plot(p["t"], values[:, j], lw=1, label=f"{state} error")
            ax.legend(fontsize=7, loc="upper right")
        else:
            ax.plot(p["t"], values, color="tab:orange", lw=1.1, label="predicted (model)")
            if name in q and "t" in q:
                vmax = vmax_of(run)
                ax.plot(
                    q["t"],
                    q[name],
                    color="tab:purple",
                    lw=1,
                    ls="-.",
                    label=f"predicted (±{vmax:g} V)" if vmax else "predicted (limited)",
                )
        if name == "x" and "ref" in p and abs(p["ref"]).max() > 0:
            ax.plot(p["t"], p["ref"], "k--", lw=0.8, label="reference")
        if name == "u":
            voltage_limit(ax, run)
        ax.set_ylabel(PREDICTED_AXES[name])
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper right")
    return fig


def bode_figure(run: Run) -> Any:
    """The closed loop's Bode figure from r1 to x (place-poles): the model's gain [dB]
    and phase [deg] from 0.1 to 100 rad/s, and the measured points of the sine runs on
    it (hollow where the analysis left a point out of the comparison)."""
    import numpy as np

    from labcli.labs.place_poles import bode_data

    data = bode_data(run)
    plt = _pyplot()
    fig, (ax_g, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    ax_g.semilogx(data["omega"], data["gain_db"], color="tab:orange", lw=1.4, label="model")
    ax_p.semilogx(data["omega"], data["phase_deg"], color="tab:orange", lw=1.4)
    points = [m for m in data["measured"] if m.get("gain")]
    for excluded in (False, True):
        chosen = [m for m in points if bool(m.get("excluded")) == excluded]
        if not chosen:
            continue
        w = np.array([m["omega"] for m in chosen], dtype=float)
        gain = 20 * np.log10(np.array([m["gain"] for m in chosen], dtype=float))
        phase = np.array([m["phase_deg"] for m in chosen], dtype=float)
        # the measured phase is known modulo 360 deg: put it next to the model's
        model = np.interp(np.log10(w), np.log10(data["omega"]), data["phase_deg"])
        phase = phase + 360.0 * np.round((model - phase) / 360.0)
        style = {"mfc": "none"} if excluded else {}
        label = "measured (left out: saturated or poor fit)" if excluded else "measured (sine runs)"
        ax_g.semilogx(w, gain, "o", color="tab:blue", label=label, **style)
        ax_p.semilogx(w, phase, "o", color="tab:blue", **style)
    ax_g.set_ylabel("gain |X/R1| [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("omega [rad/s]")
    ax_g.legend(fontsize=8, loc="lower left")
    for ax in (ax_g, ax_p):
        ax.grid(alpha=0.3, which="both")
        ax.set_xlim(data["omega"][0], data["omega"][-1])
    return fig


def save_bode(run: Run, path: str | Path) -> Path:
    """Save the Bode figure of a place-poles run (or of its prediction) to ``path``."""
    plt = _pyplot()
    fig = bode_figure(run)
    fig.axes[0].set_title(f"{run.lab}: {design_title(run)}, r1 -> x", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def extra_figures(run: Run) -> list[Any]:
    """The figures a lab adds to its run's figure in the report (place-poles: Bode)."""
    from labcli.labs.registry import find_lab

    lab = find_lab(run.lab)
    extra = getattr(lab.impl, "extra_figures", None) if lab is not None else None
    figures = extra(run) if extra is not None else []
    for fig in figures:
        fig.axes[0].set_title(f"{run.lab}: {design_title(run)} ({_stem(run)})", fontsize=10)
        fig.tight_layout()
    return figures


def _stem(run: Run) -> str:
    return Path(run.path).stem if run.path else "not saved"


def plot_runs(runs: list[Run], path: str | Path | None = None) -> Any:
    """Each lab's own figure; several runs (or stored runs) are overlaid. Returns it."""
    from labcli.labs.registry import get_lab

    plt = _pyplot()
    lab = runs[0].lab
    spec = get_lab(lab, "lab")
    fig = spec.preview_figure(runs) if all(is_preview(r) for r in runs) else spec.figure(runs)
    axes = [a for a in fig.axes if a.get_label() != "<colorbar>"]
    for a in axes:
        a.grid(alpha=0.3)
    if not axes[-1].get_xlabel():
        axes[-1].set_xlabel("t [s]")
    for a in axes:  # the grid on both axes of a log plot
        if a.get_xscale() == "log":
            a.grid(alpha=0.3, which="both")
    names = ", ".join(_stem(r) for r in runs[:3]) + (" ..." if len(runs) > 3 else "")
    if all(is_preview(r) for r in runs):
        names = "prediction, nothing run"
    title = design_title(runs[0]) if len(runs) == 1 and not runs[0].runs else ""
    fig.axes[0].set_title(f"{lab}: {title} ({names})" if title else f"{lab}: {names}", fontsize=10)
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


def locus_branches(poles: Any) -> Any:
    """The closed-loop poles ``(gains, order)`` reordered so that each column follows one
    branch of the locus (eigenvalue solvers return them in no particular order, and a
    line through unsorted poles jumps between branches)."""
    from itertools import permutations

    import numpy as np

    poles = np.array(poles, dtype=complex)
    order = poles.shape[1]
    perms = [list(p) for p in permutations(range(order))] if order <= 5 else None
    for k in range(1, len(poles)):
        prev, now = poles[k - 1], poles[k]
        if perms is None:
            poles[k] = now[np.argsort(np.argsort(prev.real))[np.argsort(now.real)]]
            continue
        cost = [np.abs(now[p] - prev).sum() for p in perms]
        poles[k] = now[perms[int(np.argmin(cost))]]
    return poles


def sgrid(ax: Any, reach: float, zeta: float | None, omega_n: float | None) -> None:
    """MATLAB's ``sgrid`` lines at the bounds the limits imply: the rays of constant
    damping ``zeta`` and the circle of natural frequency ``omega_n`` [rad/s], labelled,
    over light lines of a few other values."""
    import numpy as np

    def rays(z: float, label: str | None = None, **style: Any) -> None:
        # the two rays of damping z from the origin, into the left half-plane
        angle = np.arccos(z)
        x, y = -reach * np.cos(angle), reach * np.sin(angle)
        ax.plot([0, x], [0, y], label=label, **style)
        ax.plot([0, x], [0, -y], **style)

    for z in (0.2, 0.4, 0.6, 0.8):
        rays(z, color="0.8", lw=0.5, zorder=0)
    arc = np.linspace(np.pi / 2, 3 * np.pi / 2, 200)
    for w in np.linspace(reach / 4, reach, 4):
        ax.plot(w * np.cos(arc), w * np.sin(arc), color="0.8", lw=0.5, zorder=0)
    if zeta is not None and 0 < zeta < 1:
        rays(zeta, f"zeta = {zeta:.3g}", color="tab:green", lw=1.2, ls="--")
    if omega_n is not None and omega_n > 0:
        ax.plot(
            omega_n * np.cos(arc),
            omega_n * np.sin(arc),
            color="tab:purple",
            lw=1.2,
            ls="--",
            label=f"omega_n = {omega_n:.3g} rad/s",
        )


def root_locus(poles: Any, gains: Any, path: str | Path, *args: Any, **kwargs: Any) -> Path:
    """Save :func:`root_locus_figure` of ``poles`` over ``gains`` (and its other
    arguments) to ``path``."""
    plt = _pyplot()
    fig = root_locus_figure(poles, gains, *args, **kwargs)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def root_locus_figure(
    poles: Any,
    gains: Any,
    zeta_min: float | None = None,
    omega_n_min: float | None = None,
    title: str = "root locus",
    marked: Any = None,
    gain_name: str = "gain",
) -> Any:
    """Closed-loop poles over a gain grid, drawn as the locus's branches, with MATLAB's
    ``sgrid`` lines at the limits and the region they allow shaded.

    ``poles`` is ``(gains, order)``; the allowed region is zeta >= zeta_min (a sector
    about the negative real axis) and omega_n >= omega_n_min [rad/s] (outside a
    circle). ``marked`` are the poles of the chosen design.
    """
    import numpy as np

    plt = _pyplot()
    poles = locus_branches(poles)
    fig, ax = plt.subplots(figsize=(7, 6))
    # the view is the dominant poles': a branch far faster than the rest (a filter's
    # pole) is left off it, and said so
    size = np.nanmedian(np.abs(poles), axis=0)
    shown = list(np.argsort(size))
    off = []
    while len(shown) > 2 and size[shown[-1]] > 5 * size[shown[-2]]:
        off.append(shown.pop())
    near = np.abs(poles[:, shown])
    reach = max(float(np.nanmax(near)) * 1.15 if near.size else 1.0, 5.0)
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
    ax.contourf(X, Y, allowed.astype(float), levels=[0.5, 1.5], colors=["tab:green"], alpha=0.12)
    ax.plot([], [], color="tab:green", alpha=0.3, lw=8, label="allowed by the limits")
    sgrid(ax, reach, zeta_min, omega_n_min)
    for j in range(poles.shape[1]):
        ax.plot(
            poles[:, j].real,
            poles[:, j].imag,
            "-",
            lw=1.6,
            color="tab:blue",
            label="closed-loop poles" if j == 0 else None,
        )
    ax.plot(poles[0].real, poles[0].imag, "x", color="k", ms=8, label=f"{gain_name} = {gains[0]:g}")
    ax.plot(
        poles[-1].real,
        poles[-1].imag,
        "s",
        mfc="none",
        color="k",
        label=f"{gain_name} = {gains[-1]:g}",
    )
    if marked is not None:
        m = np.asarray(marked)
        ax.plot(m.real, m.imag, "o", ms=9, mfc="none", color="tab:red", label="design")
    for j in off:
        span = poles[:, j]
        ax.text(
            0.99,
            0.02 + 0.05 * off.index(j),
            f"off the figure: a pole from {span[0].real:.4g} to {span[-1].real:.4g}",
            transform=ax.transAxes,
            ha="right",
            fontsize=8,
            color="0.3",
        )
    ax.axhline(0, color="0.5", lw=0.5)
    ax.axvline(0, color="0.5", lw=0.5)
    ax.set_xlim(-reach, reach * 0.1)
    ax.set_ylim(-reach, reach)
    ax.set_xlabel("Re s [1/s]")
    ax.set_ylabel("Im s [1/s]")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
