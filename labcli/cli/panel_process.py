"""The live panel of a paced run (the rig, ``--realtime``), drawn by a process of its own.

Drawing the panel (rich) takes the interpreter for a millisecond at times, more on a busy
PC; on a paced run nothing but the tick may compete with the loop for it. So the panel
(:class:`~labcli.cli.live.LivePanel`) runs in ``python -m labcli.cli.panel_process``,
drawing on the same terminal, fed through a pipe: the run's side only writes what it can
without waiting (a panel that falls behind loses frames, never the loop's time), except
``pause`` and ``end``, which wait for the panel to say it has stopped (a prompt at the rig
comes next, or the result). The process runs at a lower priority (``nice`` 10: on a busy
PC the loop has the CPU first), ignores Ctrl-C (the run's process acts on it) and ends
when the pipe closes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import Any

from labcli.cli.pipe import frame, messages

#: at most this much waits for the panel's process; beyond it frames are dropped [bytes]
MAX_PENDING = 1 << 16
#: how long ``pause`` and ``end`` wait for the panel to stop [s]
ACK_TIMEOUT = 5.0


class PanelProcess:
    """A :class:`~labcli.experiment.RunMonitor` that feeds the panel's process."""

    def __init__(self, command: list[str] | None = None) -> None:
        self.command = command or [sys.executable, "-m", "labcli.cli.panel_process"]
        self.proc: subprocess.Popen | None = None
        self.pending = b""

    def start(self) -> None:
        """Start the panel's process (once), and wait until it is ready: its start-up
        (an interpreter, rich) takes a few tenths of a second of CPU, which must not
        fall in the first ticks of a run."""
        if self.proc is None:
            self.proc = subprocess.Popen(
                self.command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0
            )
            os.set_blocking(self.proc.stdin.fileno(), False)
            self._ack()

    def begin(self, info: dict[str, Any]) -> None:
        """A run starts: the panel shows it."""
        self.start()
        self._send(("begin", info))

    def __call__(self, values: dict[str, Any]) -> None:
        """The newest values (dropped if the panel is behind)."""
        self._send(("values", values))

    def pause(self) -> None:
        """Stop drawing, and wait until the panel has (a prompt comes next)."""
        self._send(("pause",), wait=True)

    def end(self, status: str, reason: str | None) -> None:
        """The runs ended: the panel shows how, and stops."""
        self._send(("end", status, reason), wait=True)

    def close(self) -> None:
        """Close the pipe: the panel's process ends."""
        if self.proc is not None:
            proc, self.proc = self.proc, None
            try:
                os.set_blocking(proc.stdin.fileno(), True)
                if self.pending:
                    proc.stdin.write(self.pending)
                proc.stdin.close()
            except OSError:
                pass
            try:
                proc.wait(timeout=ACK_TIMEOUT)
            except subprocess.TimeoutExpired:
                proc.kill()

    def _send(self, message: tuple[Any, ...], wait: bool = False) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        data = frame(message)
        stdin = self.proc.stdin
        try:
            if wait:  # this one must arrive: written whole, then its answer awaited
                os.set_blocking(stdin.fileno(), True)
                stdin.write(self.pending + data)
                self.pending = b""
                os.set_blocking(stdin.fileno(), False)
                self._ack()
                return
            if len(self.pending) + len(data) > MAX_PENDING:
                return  # the panel is behind: this frame is dropped
            self.pending += data
            written = os.write(stdin.fileno(), self.pending)
            self.pending = self.pending[written:]
        except BlockingIOError:
            pass
        except OSError:  # the panel's process is gone: the run goes on without it
            self.proc = None

    def _ack(self) -> None:
        """Wait for the panel's one-byte answer (at most :data:`ACK_TIMEOUT`)."""
        import select

        ready, _, _ = select.select([self.proc.stdout], [], [], ACK_TIMEOUT)
        if ready:
            self.proc.stdout.read(1)


def main(draw_delay: float = 0.0) -> int:
    """The panel's process: draw what comes on standard input (``draw_delay`` [s] makes
    each draw that much slower, busy: how a test plays a slow terminal). Returns the
    number of frames drawn."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the run's process acts on Ctrl-C
    if hasattr(os, "nice"):
        os.nice(10)  # a cosmetic process: the loop has the CPU first when both want it
    from labcli.cli.live import LivePanel

    panel = LivePanel()
    answer = sys.stdout.buffer
    answer.write(b"r")  # ready
    answer.flush()
    drawn = 0
    for message in messages(sys.stdin.buffer):
        kind = message[0]
        if kind == "begin":
            panel.begin(message[1])
        elif kind == "values":
            panel(message[1])
            drawn += 1
            if draw_delay:
                end = time.perf_counter() + draw_delay
                while time.perf_counter() < end:
                    pass
        elif kind == "pause":
            panel.pause()
        elif kind == "end":
            panel.end(message[1], message[2])
        if kind in ("pause", "end"):
            answer.write(b"k")
            answer.flush()
    panel.pause()
    return drawn


if __name__ == "__main__":
    main()
