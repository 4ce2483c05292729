"""Figures of runs and of frequency responses, drawn with matplotlib (imported only when
a figure is asked for), one module per kind of figure:

- :mod:`~labcli.plotting.common`: what every figure shares (colours, limit lines, saving);
- :mod:`~labcli.plotting.time`: signals over time (steps, tracking, balance, swing-up);
- :mod:`~labcli.plotting.bode`: a model's and measured frequency responses;
- :mod:`~labcli.plotting.locus`: root loci with sgrid lines;
- :mod:`~labcli.plotting.odds`: a robust search's P(meet) against the gain;
- :mod:`~labcli.plotting.runs`: a run's figure whichever its lab (through the registry).

No module here imports a lab: a lab's figure hook calls these.
"""

from labcli.plotting.bode import bode_figure
from labcli.plotting.common import design_title, save
from labcli.plotting.locus import locus_branches, root_locus, root_locus_figure, sgrid
from labcli.plotting.runs import extra_figures, plot_file, plot_run, plot_runs
from labcli.plotting.time import (
    balance_figure,
    calibration_figure,
    plot_step,
    prediction_figure,
    sine_figure,
    step_figure,
    step_markers,
    study_figure,
    swingup_figure,
    tracking_figure,
)

__all__ = [
    "balance_figure",
    "bode_figure",
    "calibration_figure",
    "design_title",
    "extra_figures",
    "locus_branches",
    "plot_file",
    "plot_run",
    "plot_runs",
    "plot_step",
    "prediction_figure",
    "root_locus",
    "root_locus_figure",
    "save",
    "sgrid",
    "sine_figure",
    "step_figure",
    "step_markers",
    "study_figure",
    "swingup_figure",
    "tracking_figure",
]
