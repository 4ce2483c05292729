"""The pieces labs share, none of them a lab:

- :mod:`~labcli.labs.kit.runs`: what any lab's runs share (one reference per run, the
  voltage limit a run was made with);
- :mod:`~labcli.labs.kit.step`: a step of the cart reference (limits, analysis, the
  limited prediction, the limited sweep);
- :mod:`~labcli.labs.kit.pendulum`: the balancing pendulum (poles, release, taps,
  controllers, balance metrics, the linear prediction);
- :mod:`~labcli.labs.kit.sweep`: one run per frequency of a sine reference (the plans,
  the fit of each run, the measured frequency response).
"""
