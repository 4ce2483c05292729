"""``labcli step-p``: proportional position control of the cart (Labs 3 and 4)."""

from __future__ import annotations

from typing import Annotated

import typer

from labcli import units
from labcli.cli.options import Common, lab_command, quantity
from labcli.cli.output import fmt, print_design, print_result
from labcli.sheets import default

LAB = "step-p"


def register(app: typer.Typer) -> None:
    """Add the command to the app."""

    @lab_command(app, LAB)
    def step_p(
        common: Common,
        k: Annotated[
            float | None,
            typer.Option(
                "--k",
                parser=quantity(units.NUMBER),
                metavar="V/m",
                help=f"Proportional gain. (default: {default(LAB, 'k')})",
            ),
        ] = None,
        step: Annotated[
            float | None,
            typer.Option(
                parser=quantity(units.LENGTH),
                metavar="LENGTH",
                help=f"Step of the cart reference (e.g. 0.15m, 15cm). "
                f"(default: {default(LAB, 'step')} m)",
            ),
        ] = None,
    ) -> None:
        """Proportional position control of the cart: u = K (x_ref - x).

        Designs the loop on the model, predicts its step response, runs it (on the
        virtual IP02 unless --backend quanser), and prints predicted against measured.

        Examples:

          labcli step-p --k 16.2 --step 0.15m --duration 3s

          labcli step-p --k 29.3 --json

          labcli step-p --no-run      (the pre-lab: prediction only)
        """
        from labcli.labs.step_p import run_step_p

        opts = common.run_options()
        result = run_step_p(opts, K=k, step=step)
        result.extra["backend"] = opts.backend
        if not common.json:
            d = result.design
            print_design(
                [
                    ("loop", f"u = K (x_ref - x), K = {fmt(d['K'], 'V/m')}"),
                    (
                        "closed loop",
                        f"{d['closed_loop_tf']['num'][0]:.4g} / (s^2 + "
                        f"{d['closed_loop_tf']['den'][1]:.4g} s + "
                        f"{d['closed_loop_tf']['den'][2]:.4g})",
                    ),
                    ("zeta, omega_n", f"{d['zeta']:.4f}, {d['omega_n']:.4f} rad/s"),
                ]
            )
        if common.plot is not None and result.run:
            from labcli.plotting import plot_file

            plot_file(result.run, common.plot)
        print_result(result, common.json)
