"""``--scope``: a live matplotlib window of x, theta and u over the last few seconds.

The window lives in a process of its own (``python -m labcli.cli.scope``), fed through a
pipe, so that drawing never holds up the run loop: the run's side only writes what it
can without waiting (a window that falls behind loses frames, never the loop's time).
When the run ends the pipe closes and the window stays, titled with how the run ended,
until it is closed.

``LABCLI_SCOPE_SAVE=FILE`` makes the window process save its last frame to FILE and exit
when the run ends (tests, and a record of what the scope showed).
"""

from __future__ import annotations

import os
import subprocess
import sys
from typing import Any

from labcli.cli.pipe import frame, messages
from labcli.errors import UsageError

#: the span of the window [s]
SPAN = 5.0
#: at most this much waits for the window process; beyond it frames are dropped [bytes]
MAX_PENDING = 1 << 20


def check_display() -> None:
    """Refuse ``--scope`` with one line where no window can be opened."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise UsageError(
            "--scope: no display to open a window on (DISPLAY is not set); after the run, "
            "--plot FILE draws its figure"
        )


class Scope:
    """A :class:`~labcli.experiment.RunMonitor` that feeds the scope's window process."""

    def __init__(self, command: list[str] | None = None) -> None:
        self.command = command or [sys.executable, "-m", "labcli.cli.scope"]
        self.proc: subprocess.Popen | None = None
        self.pending = b""

    def begin(self, info: dict[str, Any]) -> None:
        """Open the window (once) and tell it what runs."""
        if self.proc is None:
            self.proc = subprocess.Popen(self.command, stdin=subprocess.PIPE)
            os.set_blocking(self.proc.stdin.fileno(), False)
        self._send({"info": info})

    def __call__(self, values: dict[str, Any]) -> None:
        """Send the samples since the last call."""
        recent = values.get("recent")
        if recent:
            self._send({"recent": recent, "run": values.get("run", 0)})

    def pause(self) -> None:
        """Nothing to do: the window stays."""

    def end(self, status: str, reason: str | None) -> None:
        """Tell the window how the run ended and let it be."""
        self._send({"end": f"run {status}" + (f": {reason}" if reason else "")})
        self.close()

    def close(self) -> None:
        """Close the pipe (the window stays until it is closed)."""
        if self.proc is not None and self.proc.stdin is not None:
            os.set_blocking(self.proc.stdin.fileno(), True)
            try:
                if self.pending:
                    self.proc.stdin.write(self.pending)
                self.proc.stdin.close()
            except (BrokenPipeError, OSError):
                pass  # the window was closed
            self.pending = b""
            self.proc.stdin = None

    def _send(self, message: dict[str, Any]) -> None:
        if self.proc is None or self.proc.stdin is None:
            return
        if len(self.pending) < MAX_PENDING:
            self.pending += frame(message)
        try:
            written = os.write(self.proc.stdin.fileno(), self.pending)
            self.pending = self.pending[written:]
        except BlockingIOError:
            pass  # the window is behind: it gets the rest later
        except (BrokenPipeError, OSError):
            self.proc.stdin = None  # the window was closed: the run goes on


def serve(stream: Any, save: str | None = None) -> None:
    """The window: read messages from ``stream`` and draw the last :data:`SPAN` seconds
    of x, theta and u of the run followed."""
    import threading
    from collections import deque

    import matplotlib

    if save:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6))
    names = (("x", "x [m]"), ("theta", "theta [rad]"), ("u", "u [V]"))
    lines = {}
    for ax, (name, label) in zip(axes, names, strict=True):
        (lines[name],) = ax.plot([], [], lw=1)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    data: dict[str, deque] = {k: deque() for k in ("t", "x", "theta", "u")}
    state: dict[str, Any] = {"title": "labcli scope", "done": False, "limits": {}}
    lock = threading.Lock()

    def read() -> None:
        for message in messages(stream):
            with lock:
                if "info" in message:
                    info = message["info"]
                    state["title"] = f"labcli {info.get('lab', '')}: {info.get('label', '')}"
                    vmax = info.get("vmax")
                    if vmax:
                        for v in (vmax, -vmax):
                            axes[2].axhline(v, color="tab:red", lw=0.8, ls=":")
                if "recent" in message:
                    recent = message["recent"]
                    for k in data:
                        if k in recent:
                            data[k].extend(np.asarray(recent[k], dtype=float).ravel())
                    while data["t"] and data["t"][-1] - data["t"][0] > SPAN:
                        for k in data:
                            if data[k]:
                                data[k].popleft()
                if "end" in message:
                    state["title"] += f" ({message['end']})"
        with lock:
            state["done"] = True

    def draw() -> None:
        with lock:
            t = np.fromiter(data["t"], float)
            for name in ("x", "theta", "u"):
                y = np.fromiter(data[name], float)
                n = min(len(t), len(y))
                lines[name].set_data(t[:n], y[:n])
            title = state["title"]
        for ax in axes:
            ax.relim()
            ax.autoscale_view()
        if len(t):
            axes[0].set_xlim(max(0.0, t[-1] - SPAN), max(SPAN, t[-1]))
        axes[0].set_title(title, fontsize=10)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    if save:
        reader.join()
        draw()
        fig.tight_layout()
        partial = f"{save}.part.png"
        fig.savefig(partial, dpi=100)
        os.replace(partial, save)  # whole, for whoever waits for it
        return
    plt.show(block=False)
    while plt.fignum_exists(fig.number):
        draw()
        plt.pause(0.1)
        if state["done"]:
            draw()
            plt.show()  # the last frame, until the window is closed
            return


if __name__ == "__main__":
    serve(sys.stdin.buffer, os.environ.get("LABCLI_SCOPE_SAVE"))
