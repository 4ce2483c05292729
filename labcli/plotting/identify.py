"""The figure of ``labcli identify``: each held-out run measured, replayed on the base and
on the fitted file, and the residuals."""

from __future__ import annotations

from typing import Any

import numpy as np

from labcli.plotting.common import lay_out, pyplot


def identify_figure(result: Any) -> Any:
    """One row per held-out run: x (and theta where it was recorded) measured (solid
    black), replayed on the base (dashed grey) and on the fitted file (dashed colour),
    and below each the residual of both; the title gives each replay's RMS error."""
    plt = pyplot()
    rows = result.validation
    cols = 2 if any(np.ptp(r.measured["theta"]) > 1e-3 for r in rows) else 1
    fig, axes = plt.subplots(
        2 * len(rows), cols, figsize=(7.5 * cols, 3.4 * len(rows) + 0.6), squeeze=False,
        gridspec_kw={"height_ratios": [3, 1] * len(rows)},
    )  # fmt: skip
    for i, row in enumerate(rows):
        for j, (name, unit, scale) in enumerate(
            (("x", "mm", 1000.0), ("theta", "deg", 180 / np.pi))
        ):
            if j >= cols:
                break
            top, bottom = axes[2 * i, j], axes[2 * i + 1, j]
            meas = row.measured[name]
            top.plot(row.t, meas * scale, "k-", lw=1.2, label="measured")
            top.plot(row.t, row.base[name] * scale, "--", color="0.55", lw=1.0, label="base")
            top.plot(
                row.t, row.fitted[name] * scale, "--", color="tab:blue", lw=1.0, label="fitted"
            )
            top.set_ylabel(f"{name} [{unit}]")
            top.set_title(
                f"{row.run} ({row.lab}): rms base {row.rms_base * 1000:.3g} mm, "
                f"fitted {row.rms_fitted * 1000:.3g} mm",
                fontsize=9,
            )
            top.legend(fontsize=8, loc="best")
            bottom.plot(row.t, (row.base[name] - meas) * scale, color="0.55", lw=0.8)
            bottom.plot(row.t, (row.fitted[name] - meas) * scale, color="tab:blue", lw=0.8)
            bottom.axhline(0.0, color="k", lw=0.5)
            bottom.set_ylabel(f"residual [{unit}]", fontsize=8)
            bottom.set_xlabel("t [s]")
    lay_out(fig)
    return fig
