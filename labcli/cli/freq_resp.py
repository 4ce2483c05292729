"""``labcli freq-resp``: the cart's closed-loop frequency response under P or PD control."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any

import typer

from labcli import units
from labcli.cli.options import (
    Common,
    flat,
    lab_command,
    quantity_band,
    quantity_list_option,
    quantity_option,
)
from labcli.cli.output import print_design, print_frequency_table
from labcli.sheets import load_sheet

if TYPE_CHECKING:
    from labcli.experiment import LabResult

LAB = "freq-resp"
_LOOP = "Loop"
_MEASURE = "Measurement"
#: the most rows of the frequency table (a chirp's estimate is thinned to these)
TABLE_ROWS = 12


def _print_design(result: Any) -> None:
    from labcli.labs.freq_resp import design_items

    print_design(design_items(result.design))


def _print_table(result: Any) -> None:
    predicted = (result.predicted or {}).get("frequency_response") or []
    measured = (result.measured or {}).get("frequency_response") or []
    step = max(1, -(-len(predicted) // TABLE_ROWS))
    print_frequency_table(predicted[::step], measured[::step], "frequency response, r -> x")


@lab_command(summary=_print_design, tables=_print_table)
def freq_resp(
    common: Common,
    k: quantity_option("--k", units.NUMBER, "P gain.", LAB, metavar="V/m", panel=_LOOP) = None,
    kd: quantity_option(
        "--kd", units.NUMBER, "PD gain Kd (PD control).", LAB, metavar="V*s/m", panel=_LOOP
    ) = None,
    zero: quantity_option(
        "--zero", units.NUMBER, "PD zero a, at s = -a (1/s).", LAB, metavar="A", panel=_LOOP
    ) = None,
    pole: quantity_option(
        "--pole", units.NUMBER, "PD filtering pole p (1/s).", LAB, metavar="P", panel=_LOOP
    ) = None,
    omega: quantity_list_option(
        "--omega",
        units.ANGULAR_FREQUENCY,
        "Sine frequencies, one run each, e.g. 1,2,5,10rad/s.",
        load_sheet(LAB)["sine"]["omegas"],
        panel=_MEASURE,
    ) = None,
    chirp: Annotated[
        # one value on the command line, parsed to the band's two ends
        str | None,
        typer.Option(
            parser=quantity_band(units.ANGULAR_FREQUENCY),
            metavar="LOW:HIGH",
            help="Instead of --omega: one swept-sine run over this band, e.g. 0.5:20rad/s "
            f"(a {load_sheet(LAB)['chirp']['sweep']:g} s sweep unless --duration).",
            rich_help_panel=_MEASURE,
        ),
    ] = None,
    amp: quantity_option(
        "--amp", units.LENGTH, "Amplitude of the reference.", LAB, panel=_MEASURE
    ) = None,
) -> LabResult:
    """The cart's closed-loop frequency response: measured gain and phase of x against
    the reference beside the model's Bode, with the bandwidth and the peak.

    P control (u = K (r - x)) by default, PD (C(s) = Kd (s + a) / (s/p + 1)) with --kd or
    --zero. One sine run per frequency in one file, or one chirp run.

    Examples:

      labcli freq-resp                                  (K = 16.2 V/m at 1, 2, 5, 10 rad/s)

      labcli freq-resp --k 30 --omega 1,2,5,10,20rad/s --plot bode.png

      labcli freq-resp --kd 5.62 --zero 12 --chirp 0.5:20rad/s --json

      labcli freq-resp --no-run --plot pre.png          (the model's Bode, nothing run)
    """
    from labcli.labs.freq_resp import run_freq_resp

    return run_freq_resp(
        common.run_options(),
        k=k,
        kd=kd,
        zero=zero,
        pole=pole,
        omegas=flat(omega),
        chirp=chirp,
        amp=amp,
    )
