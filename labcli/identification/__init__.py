"""``labcli identify``: the rig in front of you, measured from its own runs.

:func:`identify` fits a params file's realism and rig keys to recorded runs by replaying
their voltages on the simulator itself (:mod:`labcli.identification.replay`).
docs/identify.md describes the method, the runs that determine each key, and its limits.
"""

from __future__ import annotations

from typing import Any

__all__ = ["identify"]


def identify(*args: Any, **kwargs: Any) -> Any:
    """:func:`labcli.identification.procedure.identify` (imported on first use)."""
    from labcli.identification.procedure import identify as run

    return run(*args, **kwargs)
