"""Messages through a pipe to a process of the run's own (labcli.cli.pipe)."""

import io

import numpy as np

from labcli.cli.pipe import frame, messages


def test_messages_come_back_in_order_and_a_cut_one_ends_the_stream():
    sent = [("begin", {"lab": "lqr"}), {"recent": {"t": np.arange(3.0)}}, ("end", "complete", None)]
    stream = io.BytesIO(b"".join(frame(m) for m in sent) + frame("cut")[:-2])
    got = list(messages(stream))
    assert got[0] == sent[0] and got[2] == sent[2] and len(got) == 3
    assert np.array_equal(got[1]["recent"]["t"], np.arange(3.0))
