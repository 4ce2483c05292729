"""``labcli identify``: fit the rig's keys to its own runs (:mod:`labcli.identify`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from labcli.cli.options import Common, check_figure_path, lab_command


@lab_command()
def identify(
    common: Common,
    runs: Annotated[
        list[Path] | None,
        typer.Argument(
            metavar="RUNS...",
            help="Run files to fit (any labcli run: the rig, the simulator, import).",
        ),
    ] = None,
    run: Annotated[
        bool,
        typer.Option(
            "--run",
            help="Record the identification experiment instead (ramps, braked steps, a PRBS; "
            "--out names its run file).",
        ),
    ] = False,
    pendulum: Annotated[
        bool,
        typer.Option("--pendulum", help="With --run: end with a free swing of the pendulum."),
    ] = False,
    stages: Annotated[
        str | None,
        typer.Option(
            "--stages",
            metavar="KIND,...",
            help="With --run: only these stages, of ramp, step, prbs, swing (default: all; "
            "swing with --pendulum).",
        ),
    ] = None,
    base: Annotated[
        str | None,
        typer.Option(
            "--base",
            metavar="FILE|NAME",
            help="The params file the fit starts from; every key not fitted is copied from "
            "it. (default: --params, else ip02)",
        ),
    ] = None,
    fit: Annotated[
        str,
        typer.Option(
            "--fit",
            metavar="auto|KEY,...",
            help="The keys to fit; auto: those the runs determine. (default: auto)",
        ),
    ] = "auto",
    validate: Annotated[
        list[Path] | None,
        typer.Option(
            "--validate",
            metavar="RUN.h5",
            help="A run held out of the fit to check it on (repeat for more; default: every "
            "fourth of RUNS).",
        ),
    ] = None,
    bootstrap: Annotated[
        int,
        typer.Option(
            "--bootstrap",
            metavar="N",
            min=0,
            max=1000,
            help="Intervals from N refits on reweighted runs (0: from the Jacobian).",
        ),
    ] = 0,
    report: Annotated[
        Path | None,
        typer.Option("--report", metavar="FILE.html", help="Write a report page of the fit."),
    ] = None,
    jobs: Annotated[
        int,
        typer.Option(
            "--jobs", "-j", min=1, max=64, help="Threads the replays run on. (default: 2)"
        ),
    ] = 2,
    keep_worse: Annotated[
        bool,
        typer.Option(
            "--keep-worse",
            help="Write the fitted file even if it predicts the held-out runs worse than the "
            "base (--force only replaces an existing file).",
        ),
    ] = False,
) -> Any:
    """Fit the rig in front of you from its own runs: its wiring sign, delay, actuator
    gain, friction and amplifier limit, and with the pendulum hanging its length and
    pivot damping; or, with --run, record the runs that determine them.

    Each run's recorded voltage is replayed on the simulator itself (the same physics the
    predictions use) and the keys are chosen so that it moves as the rig did. Some runs
    are held out and replayed on the base and on the fitted file: the fitted file (--out
    FILE.toml) is written only if it predicts them better, or as well (a tie), unless
    --keep-worse; --force only lets it replace an existing file. No output may be one
    of the runs, --validate or the base file, nor another output. A key the runs cannot
    determine keeps its base value and is named, with the experiment that would
    determine it (docs/identify.md).

    Examples:

      labcli identify --run --out ident.h5           (about 2 minutes on the rig)

      labcli identify ident.h5 --out my-rig.toml

      labcli identify k8.h5 k16.h5 k30.h5 --validate pd.h5 --bootstrap 50 --plot fit.png

      labcli step-p --params my-rig.toml             (the simulated rig is now yours)
    """
    from labcli.errors import UsageError

    if run or not runs:
        from labcli.labs.identify import parse_stages, run_identification, stage_duration

        opts = common.run_options()  # the shared options, checked as every lab checks them
        stage_duration(opts)
        parse_stages(stages, pendulum)
        if runs:
            raise UsageError("--run records the experiment; RUNS are fitted: give one of the two")
        if not run and not opts.no_run:  # --no-run alone: the experiment's plan
            raise UsageError("give the run files to fit (RUNS), or --run to record them")
        return run_identification(opts, pendulum=pendulum, stages_of=stages)
    if pendulum or stages:
        raise UsageError("--pendulum and --stages go with --run (they choose its stages)")
    if keep_worse and common.out is None:
        raise UsageError("--keep-worse says to write the fitted file: give --out FILE.toml")
    _fit(common, runs, base, fit, validate or [], bootstrap, report, jobs, keep_worse)
    raise typer.Exit(0)


def _fit(
    common: Common,
    runs: list[Path],
    base: str | None,
    fit: str,
    validate: list[Path],
    bootstrap: int,
    report: Path | None,
    jobs: int,
    keep_worse: bool,
) -> None:
    """``labcli identify RUNS...``: the fit, its tables or JSON, and its files."""
    from labcli.identification.keys import parse_fit
    from labcli.identification.procedure import identify as fit_runs
    from labcli.outputs import check_distinct, check_output, write_all
    from labcli.params import params_file

    keys = parse_fit(fit)
    out, plot, force = common.out, common.plot, common.force
    base_option = "--base" if base is not None else "--params"
    base = base or (None if common.params is None else str(common.params))
    outputs = [("--out", out), ("--plot", plot), ("--report", report)]
    inputs = [("run", r) for r in runs] + [("--validate", v) for v in validate]
    check_distinct(outputs, [*inputs, (base_option, params_file(base))])
    if plot is not None:
        check_figure_path(plot)
    for option, path in outputs:
        if path is not None:
            check_output(path, option, force)
    progress = None if common.json else _progress()
    result = fit_runs(
        runs,
        base=base or "ip02",
        fit=keys,
        validate=validate,
        bootstrap_count=bootstrap,
        seed=common.seed,
        jobs=jobs,
        progress=progress,
    )
    if progress is not None:
        progress.done()
    if common.json:
        typer.echo(json.dumps(result.to_dict(), indent=2, default=float))
    else:
        _print(result)
    if not result.acceptable and not keep_worse:
        sys.stderr.write(
            "labcli: error: the fitted file predicts the held-out runs worse than the "
            "base; nothing written (--keep-worse writes it anyway)\n"
        )
        raise typer.Exit(1)
    files = []
    if out is not None:
        text = result.toml(result.sources())
        files.append((out, lambda p: p.write_text(text, encoding="utf-8")))
    if plot is not None or report is not None:
        from labcli.plotting.identify import identify_figure

        fig = identify_figure(result)
        if plot is not None:
            files.append((plot, lambda p: fig.savefig(p, dpi=110)))
        if report is not None:
            from labcli.identification.page import report_html

            page = report_html(result, fig)
            files.append((report, lambda p: p.write_text(page, encoding="utf-8")))
    write_all(files)  # every output whole and in place together, or none of them
    if not common.json:
        for what, path in (("params", out), ("figure", plot), ("report", report)):
            if path is not None:
                typer.echo(f"wrote {path} ({what})")


class _progress:
    """One line on stderr saying what the fit is doing (a terminal only)."""

    def __init__(self) -> None:
        self.live = sys.stderr.isatty()

    def __call__(self, what: str) -> None:
        if self.live:
            sys.stderr.write(f"\ridentify: {what:<60.60}")
            sys.stderr.flush()

    def done(self) -> None:
        if self.live:
            sys.stderr.write("\r" + " " * 72 + "\r")
            sys.stderr.flush()


def _three(row: Any, name: str) -> str:
    """A metric measured / replayed on the base / on the fitted file."""
    vals = [m.get(name) for m in (row.metrics_measured, row.metrics_base, row.metrics_fitted)]
    if all(x is None for x in vals):
        return ""
    return " / ".join("-" if x is None else f"{x:.4g}" for x in vals)


def _print(result: Any) -> None:
    from rich.table import Table

    from labcli.cli.output import console

    out = console()
    t = Table("key", "base", "fitted", "95 % interval", title="fitted keys", title_justify="left")
    kept = []
    rate = result.rate
    for key, f in result.keys.items():
        base, value = f.shown(f.base, rate), f.shown(f.value, rate)
        if f.identifiable:
            interval = (
                f"[{f.shown(f.low, rate)}, {f.shown(f.high, rate)}]" if f.low is not None else ""
            )
            t.add_row(key, base, value, interval)
        else:
            t.add_row(key, base, f"{value} (not fitted)", "")
            kept.append(f"{key}: {f.why}")
    out.print(t)
    for line in kept:
        out.print(f"not identifiable: {line}", markup=False)
    v = Table(
        "held-out run", "lab", "rms base [mm]", "rms fitted [mm]", "rise time [s]",
        "overshoot [%]", title="validation: measured / base / fitted", title_justify="left",
    )  # fmt: skip
    for row in result.validation:
        v.add_row(
            row.run,
            row.lab,
            f"{row.rms_base * 1000:.3g}",
            f"{row.rms_fitted * 1000:.3g}",
            _three(row, "rise_time"),
            _three(row, "overshoot"),
        )
    out.print(v)
    for note in result.notes:
        out.print(f"note: {note}", markup=False)
    out.print(f"fitted in {result.seconds:.1f} s", markup=False)
