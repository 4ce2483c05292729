"""Figures over time: step responses with MATLAB's stepinfo markers, tracked references
and sine fits, balancing, swing-up, calibration counts, studies, and the pre-lab figure
of a prediction alone."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from labcli.plotting.common import (
    FAMILY,
    colour_bar,
    design_label,
    edge_lines,
    family,
    fit_voltage_axis,
    new_figure,
    stem,
    subs_of,
    track_limit_of,
    vmax_of,
    voltage_limit,
)
from labcli.signals import sine_omega

if TYPE_CHECKING:
    from labcli.storage import Run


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
    os_ = m.get("overshoot")
    if isinstance(os_, float):
        # the overshoot is drawn at the response's extreme in the step's direction (the
        # metric "peak" is MATLAB's peak absolute value, which for a step down or a
        # negative response may lie elsewhere)
        ys = np.asarray(y, dtype=float)
        i = int(np.nanargmax(ys if rising else -ys))
        tp, peak = float(np.asarray(t)[i]), float(ys[i])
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
    r = run.predicted_rig
    if "t" in r and "x" in r and alone:
        ax_x.plot(
            r["t"],
            r["x"],
            color="tab:green",
            lw=1.8,
            ls=":",
            zorder=4,
            label="predicted (your rig)",
        )
        if "u" in r:
            ax_u.plot(r["t"], r["u"], color="tab:green", lw=1.4, ls=":", zorder=4)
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
        fit_voltage_axis(ax_u, run)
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
        omega = sine_omega(sub.attrs)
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


def _balance_axes(runs: list[Run], axes: Any, observer: bool) -> None:
    """Cart (with its reference), angle and voltage (with the ±vmax limit), and the
    prediction dashed where the lab made one of the run; with the observer, estimates
    against the measured states and the two velocity estimates."""
    ax = axes
    alone = len(runs) == 1
    for sub in runs:
        s, p = sub.signals, sub.predicted
        lab = sub.attrs.get("label") or stem(sub)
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
        r = sub.predicted_rig
        if alone and "t" in r:
            for i, name in enumerate(("x", "theta")):
                if name in r:
                    ax[i].plot(
                        r["t"], r[name], color="tab:green", lw=1.6, ls=":", zorder=4,
                        label="predicted (your rig)",
                    )  # fmt: skip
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

    fig, ax = new_figure(1, 4)
    subs = subs_of(runs)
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


def step_figure(runs: list[Run]) -> Any:
    """Step responses (measured and predicted) over the voltage. One run in full (the
    levels, the band); several overlaid in a colour each, labelled by their design, the
    predictions dashed; a family of many in a colour map with a colour bar."""
    fig, axes = new_figure(2, 6, [3, 1])
    subs = subs_of(runs)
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


#: the most sine runs drawn one panel each (more are overlaid on one)
SINE_PANELS = 6


def sine_figure(runs: list[Run]) -> Any:
    """Each sine run in a panel of its own (up to :data:`SINE_PANELS`, one per
    frequency): the reference, the measured response (solid), the model's prediction
    (dashed) and the sinusoids fitted after the transient (shaded), titled with the
    frequency and the fitted gain and phase; the voltages below, with the ±vmax limit."""
    subs = subs_of(runs)
    if len(subs) > SINE_PANELS:
        fig, axes = new_figure(2, 6, [3, 1])
        _sine_axes(subs, axes)
        return fig
    fig, axes = new_figure(len(subs) + 1, 2.4 * len(subs) + 2.0, [3] * len(subs) + [2])
    for i, (sub, ax) in enumerate(zip(subs, axes[:-1], strict=True)):
        _sine_panel(sub, ax, axes[-1], f"C{i}")
    axes[-1].set_ylabel("u [V]")
    voltage_limit(axes[-1], subs[0])
    axes[-1].legend(loc="upper right", fontsize=7, ncol=min(len(subs), 3))
    return fig


def _sine_panel(sub: Run, ax: Any, ax_u: Any, colour: str) -> None:
    """One sine run: reference, measured, predicted, fits; its voltage on ``ax_u``."""
    import math

    import numpy as np

    from labcli.analysis import fit_sine

    s, p, q = sub.signals, sub.predicted, sub.predicted_limited
    omega = sine_omega(sub.attrs)
    ax.plot(s["t"], s["ref"], "k:", lw=0.9, label="reference")
    ax.plot(s["t"], s["x"], lw=1.1, color=colour, label="measured x")
    if "x" in p and "t" in p:
        ax.plot(p["t"], p["x"], "--", color="tab:orange", lw=1.0, label="predicted x (model)")
    if "x" in q and "t" in q:
        vmax = vmax_of(sub)
        ax.plot(
            q["t"],
            q["x"],
            "-.",
            color="tab:purple",
            lw=1.0,
            label=f"predicted x (±{vmax:g} V)" if vmax else "predicted x (limited)",
        )
    title = f"{sub.attrs.get('label') or stem(sub)}"
    if omega:
        design = sub.attrs.get("design") or {}
        transient = float(design.get("transient", min(4.0, float(s["t"][-1]) / 3)))
        fx = fit_sine(s["t"], s["x"], float(omega), transient)
        fr = fit_sine(s["t"], s["ref"], float(omega), transient)
        title = f"omega = {float(omega):.3g} rad/s ({float(omega) / (2 * math.pi):.3g} Hz)"
        if fx is not None and fr is not None and fr.amplitude > 0:
            tt = s["t"][s["t"] >= transient]
            fitted = fx.amplitude * np.sin(float(omega) * tt + fx.phase) + fx.offset
            ax.plot(tt, fitted, color=colour, lw=3, alpha=0.3, label="fitted sinusoid")
            phase = (math.degrees(fx.phase - fr.phase) + 180.0) % 360.0 - 180.0
            title += f": gain {fx.amplitude / fr.amplitude:.3g}, phase {phase:.3g} deg"
    ax.text(  # inside the panel: the figure's own title sits above the first one
        0.01,
        0.97,
        title,
        transform=ax.transAxes,
        va="top",
        fontsize=8,
        bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 1.5},
    )
    ax.set_ylabel("x, ref [m]")
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    label = f"{float(omega):.3g} rad/s" if omega else "u"
    ax_u.plot(s["t"], s["u"], lw=0.8, color=colour, label=label)


def tracking_figure(runs: list[Run]) -> Any:
    """A reference (pulse, triangle, ...) and the response, over the voltage."""
    fig, axes = new_figure(2, 6, [3, 1])
    for sub in subs_of(runs):
        s = sub.signals
        axes[0].plot(s["t"], s["ref"], "k--", lw=0.8)
        (line,) = axes[0].plot(
            s["t"], s["x"], lw=1.1, label=f"x ({sub.attrs.get('label') or stem(sub)})"
        )
        axes[1].plot(s["t"], s["u"], lw=0.8, color=line.get_color())
    axes[0].set_ylabel("x, ref [m]")
    axes[1].set_ylabel("u [V]")
    axes[0].legend(loc="upper right", fontsize=8)
    return fig


def balance_figure(runs: list[Run], observer: bool = False) -> Any:
    """Cart, angle and voltage (with the observer: estimates and both velocities)."""
    fig, axes = new_figure(3, 7)
    _balance_axes(subs_of(runs), axes, observer=observer)
    return fig


def swingup_figure(runs: list[Run]) -> Any:
    """Angle, energy, mode, cart position and voltage of each swing-up; a family of
    many (a Monte Carlo kept with its signals) in a colour map with a colour bar."""
    fig, axes = new_figure(5, 9.5)
    subs = subs_of(runs)
    _swingup_axes(subs, axes)
    if len(subs) > FAMILY:
        _, key, values = family(subs)
        colour_bar(fig, axes.tolist(), key, values)
    return fig


def calibration_figure(runs: list[Run]) -> Any:
    """The calibrated encoder's counts in each trial."""
    fig, ax = new_figure(1, 4)
    _calibration_axes(runs, ax)
    return fig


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
    fig, axes = new_figure(len(names), 2.3 * len(names) + 1.2)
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
