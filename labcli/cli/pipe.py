"""Messages to a process of the run's own (the scope's window, the panel), through a pipe:
each a pickled object after its length (4 bytes, little-endian)."""

from __future__ import annotations

import pickle
import struct
from collections.abc import Iterator
from typing import Any


def frame(message: Any) -> bytes:
    """``message`` as it goes down the pipe."""
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    return struct.pack("<I", len(data)) + data


def messages(stream: Any) -> Iterator[Any]:
    """The messages on ``stream``, until it closes (or a message is cut short)."""
    while True:
        head = stream.read(4)
        if len(head) < 4:
            return
        (size,) = struct.unpack("<I", head)
        body = stream.read(size)
        if len(body) < size:
            return
        yield pickle.loads(body)
