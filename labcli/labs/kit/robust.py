"""The labs' robust searches: their options checked, the search run on the lab's rigs,
and its answer in one line (:mod:`labcli.robust` computes)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from labcli.errors import UsageError

#: the design models that run the candidates on the simulator (the rest are searched on
#: the linear or the limited model)
ON_RIGS = ("rig", "robust")


def check_robust(
    design_model: str,
    robust: int | None,
    scatter: list[str] | None,
    params: Any,
    search: bool,
    what: str = "the gain",
) -> dict[str, tuple[float, float]]:
    """The ranges the robust search draws rigs from (``--scatter``, else the params
    file's intervals), checked with its options before any work; empty for every other
    design model (and ``rig``: the params file's own rig)."""
    from labcli.robust import DEFAULT_RIGS, parse_scatter

    if design_model not in ON_RIGS:
        # (the default typed, as --help shows it, is accepted: it changes nothing)
        if (robust is not None and robust != DEFAULT_RIGS) or scatter:
            raise UsageError("--robust and --scatter go with --search --design-model robust")
        return {}
    if not search:
        raise UsageError(f"--design-model {design_model} chooses {what} of --search: give --search")
    if design_model == "rig":
        if (robust is not None and robust != DEFAULT_RIGS) or scatter:
            raise UsageError(
                "--design-model rig searches the params file's own rig; --robust and "
                "--scatter go with --design-model robust"
            )
        return {}
    if robust is not None and not 1 <= robust <= 100_000:
        raise UsageError(f"--robust: the rigs drawn lie in [1, 100000], got {robust}")
    ranges = parse_scatter(scatter, params)
    if not ranges:
        raise UsageError(
            "--design-model robust draws rigs from what is not known about yours: give "
            "--scatter KEY=LOW:HIGH (or KEY=PCT%), or a params file whose keys carry "
            "interval = [low, high] (labcli identify --bootstrap writes them)"
        )
    return ranges


def search_on_rigs(
    opts: Any,
    lab: str,
    grid: Sequence[dict[str, float]],
    controller_of: Callable[[np.ndarray], Any],
    step: float,
    duration: float,
    ranges: dict[str, tuple[float, float]],
    robust: int | None,
    tr_max: float | None,
    os_max: float | None,
) -> Any:
    """The robust (or, with no ranges, the rig) search over the designs ``grid``: each
    run on the simulator as ``--params`` of each drawn rig would run it (the rig search:
    on the params file's own rig, its seed and noise, so that the chosen design's run
    there measures what the search saw)."""
    from labcli.experiment import rig_request
    from labcli.robust import DEFAULT_RIGS, robust_search

    rigs = (robust or DEFAULT_RIGS) if ranges else 1
    return robust_search(
        opts.params,
        rig_request(opts, lab),
        grid,
        controller_of,
        step,
        opts.rate,
        duration,
        opts.seed,
        ranges,
        rigs,
        tr_max,
        os_max,
        opts.progress,
    )


def _limits(os_max: float | None, tr_max: float | None) -> str:
    parts = [f"tr <= {tr_max:g} s" if tr_max is not None else ""]
    parts.append(f"Mp <= {os_max:g} %" if os_max is not None else "")
    return " and ".join(p for p in parts if p)


def settings_text(settings: dict[str, float]) -> str:
    """``K = 16.2 V/m`` or ``Kd = 4.7 V s/m, zero 25 1/s``."""
    units = {"K": "V/m", "Kd": "V s/m", "zero": "1/s"}
    return ", ".join(f"{k} = {v:g} {units.get(k, '')}".rstrip() for k, v in settings.items())


def robust_note(answer: Any, design_model: str, os_max: float | None, tr_max: float | None) -> str:
    """One line: the search's answer and its odds, or that no design meets the spec."""
    spec = _limits(os_max, tr_max)
    if answer.best is None:
        return (
            f"{design_model} search: no design meets {spec} on any of the {answer.rigs} "
            "rig(s) drawn; nothing run"
        )
    best = answer.best
    if design_model == "rig":
        return f"rig search: {settings_text(best.settings)} meets {spec} on the params file's rig"
    low, high = best.interval()
    return (
        f"robust search: {settings_text(best.settings)} meets {spec} on "
        f"{best.p_meet:.0%} of {answer.rigs} rigs drawn (95 % interval "
        f"[{low:.0%}, {high:.0%}])"
    )


def odds_items(design: dict[str, Any]) -> list[tuple[str, str]]:
    """The design block's lines of a robust search (``design.robust``): the rigs it drew
    and, for the design chosen, "P on your rig 0.90 [0.87, 0.93] (400 rigs)"; the
    terminal and the report both show them."""
    robust = design.get("robust")
    if not robust:
        return []
    spread = ", ".join(
        f"{k} in [{lo:.4g}, {hi:.4g}]" for k, (lo, hi) in (robust.get("scatter") or {}).items()
    )
    items = [("robust search", f"{robust['rigs']} rig(s)" + (f": {spread}" if spread else ""))]
    best = robust.get("best")
    if best is None:
        items.append(("P on your rig", "no design meets the spec on any rig drawn"))
    else:
        items.append(
            (
                "P on your rig",
                f"{best['p_meet']:.2f} [{best['p_low']:.2f}, {best['p_high']:.2f}] "
                f"({best['rigs']} rigs)",
            )
        )
    return items


def run_verdict(measured: dict[str, Any] | None, os_max: float | None, tr_max: float | None) -> str:
    """Whether the run of the chosen design met the limits the search chose it for."""
    if not measured:
        return "the run measured nothing to judge"
    tr, mp = measured.get("rise_time"), measured.get("overshoot")
    misses = []
    if tr_max is not None and (tr is None or tr > tr_max):
        misses.append("tr " + ("not reached" if tr is None else f"{tr:.4g} s > {tr_max:g} s"))
    if os_max is not None and (mp is None or mp > os_max):
        misses.append("Mp " + ("not reached" if mp is None else f"{mp:.4g} % > {os_max:g} %"))
    if misses:
        return "this run misses the limits: " + ", ".join(misses)
    return f"this run meets {_limits(os_max, tr_max)}"
