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


def plot_step(run: Run, ax_x: Any, ax_u: Any, label: str = "") -> None:
    """Step response: reference, measured and predicted position, 10/90 % and the
    overshoot band, and the voltage."""
    s, p, m = run.signals, run.predicted, run.metrics
    tag = f" {label}" if label else ""
    if "ref" in s and len(s["ref"]):
        ax_x.plot(s["t"], s["ref"], "k--", lw=1, label="reference")
    if "t" in p and "x" in p:
        ax_x.plot(p["t"], p["x"], color="tab:orange", lw=1.2, label=f"predicted{tag}")
    ax_x.plot(s["t"], s["x"], color="tab:blue", lw=1.2, label=f"measured{tag}")
    final = m.get("final_value")
    if isinstance(final, float) and final:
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
        ax_u.plot(s["t"], s["u"], color="tab:blue", lw=1)
    if "u" in p and "t" in p:
        ax_u.plot(p["t"], p["u"], color="tab:orange", lw=1)
    ax_x.set_ylabel("x [m]")
    ax_u.set_ylabel("u [V]")
    ax_u.set_xlabel("t [s]")
    ax_x.legend(loc="lower right", fontsize=8)
    ax_x.grid(alpha=0.3)
    ax_u.grid(alpha=0.3)


def plot_run(run: Run, path: str | Path | None = None) -> Any:
    """The lab's figure of one run; saved to ``path`` when given. Returns the figure."""
    plt = _pyplot()
    fig, (ax_x, ax_u) = plt.subplots(
        2, 1, sharex=True, figsize=(8, 6), gridspec_kw={"height_ratios": [3, 1]}
    )
    runs = run.runs or [run]
    for i, sub in enumerate(runs):
        plot_step(sub, ax_x, ax_u, label=str(sub.attrs.get("label") or (i if run.runs else "")))
    ax_x.set_title(f"{run.lab}: {Path(run.path).name} ({run.status})")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig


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
