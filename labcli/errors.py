"""The errors labcli raises on purpose, each mapped to one line and an exit status."""

from __future__ import annotations


class LabcliError(Exception):
    """A failure the user should see as one line (exit status 1)."""

    exit_code = 1


class UsageError(LabcliError):
    """Bad input from the user: a value, a file or a combination of options (exit 2)."""

    exit_code = 2


class ParamsError(UsageError):
    """A parameters or lab-sheet file that is missing, malformed or inconsistent."""


class RunFileError(LabcliError):
    """A run file that is damaged, hostile or of a newer format (exit 1)."""


class InputFileError(RunFileError):
    """An input that is not there or not a run file at all: missing, a folder, not
    readable, not HDF5 (exit 2 in every command, like any bad input)."""

    exit_code = 2


class Stopped(LabcliError):
    """The user stopped labcli (Ctrl-C, SIGTERM, SIGHUP, no answer at a prompt): exit 130.

    A stop signal becomes this at the edge of each command, so that the CLI framework,
    which swallows ``KeyboardInterrupt``, passes the reason through.
    """

    exit_code = 130


class RunAborted(Exception):
    """Raised during a run to end it as ``aborted`` with exactly ``reason``
    (e.g. ``watchdog expired``); the loop writes 0 V and keeps every sample."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason
