"""What the runs of any lab share: one reference per run of a file, and the settings a
run was made with."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from labcli.signals import Reference
    from labcli.storage import Run


def references(refs: Sequence[Reference]) -> Callable[[list[int]], Callable[[float], Any]]:
    """The reference function of the runs with given indices (one value per run)."""

    def of(idx: list[int]) -> Callable[[float], Any]:
        if len(idx) == 1:
            return refs[idx[0]].values
        chosen = [refs[i] for i in idx]
        return lambda t: np.array([float(r.values(t)) for r in chosen])

    return of


def vmax_of(run: Run) -> float | None:
    """The voltage limit the run was made with [V] (None: not recorded, e.g. imported)."""
    vmax = ((run.attrs.get("params") or {}).get("rig") or {}).get("vmax")
    return float(vmax) if isinstance(vmax, int | float) else None
