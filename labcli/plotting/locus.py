"""Root-locus figures: the closed-loop poles over a gain grid, with MATLAB's sgrid lines at
the limits."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from labcli.plotting.common import lay_out, new_figure
from labcli.plotting.reuse import done_with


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
    over light lines of a few other values, each marked with its value (the damping, or
    the natural frequency in rad/s)."""
    import numpy as np

    def rays(z: float, label: str | None = None, **style: Any) -> None:
        # the two rays of damping z from the origin, into the left half-plane
        angle = np.arccos(z)
        x, y = -reach * np.cos(angle), reach * np.sin(angle)
        ax.plot([0, x], [0, y], label=label, **style)
        ax.plot([0, x], [0, -y], **style)

    light = {"color": "0.55", "fontsize": 7, "zorder": 0}
    for z in (0.2, 0.4, 0.6, 0.8):
        rays(z, color="0.8", lw=0.5, zorder=0)
        # each light line carries its value, as MATLAB's sgrid: the damping at the ray's
        # end, the natural frequency where its circle crosses the negative real axis
        angle = np.arccos(z)
        ax.text(-0.97 * reach * np.cos(angle), 0.97 * reach * np.sin(angle), f"{z:g}", **light)
    arc = np.linspace(np.pi / 2, 3 * np.pi / 2, 200)
    for w in np.linspace(reach / 4, reach, 4):
        ax.plot(w * np.cos(arc), w * np.sin(arc), color="0.8", lw=0.5, zorder=0)
        ax.text(-w, 0.0, f"{w:.3g}", ha="right", va="bottom", **light)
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
    from labcli.outputs import write_replacing

    fig = root_locus_figure(poles, gains, *args, **kwargs)
    try:
        write_replacing(Path(path), lambda p: fig.savefig(p, dpi=110), "--rlocus")
    finally:
        done_with(fig)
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

    poles = locus_branches(poles)
    fig, ax = new_figure(1, 6, width=7)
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
    lay_out(fig)
    return fig
