"""The flat replay ring buffer: wrap-around, uniform sampling, exact state round trip."""

import numpy as np
import pytest

from rllib_depoint.policies.buffer import FlatReplayBuffer


def _rows(start, n):
    x = np.arange(start, start + n, dtype=np.float32)
    return {"a": x, "b": np.stack([x, -x], 1)}


def test_ring_wraps_and_keeps_newest():
    buf = FlatReplayBuffer(5, {"a": (), "b": (2,)}, seed=0)
    buf.add(_rows(0, 3))
    buf.add(_rows(3, 4))  # 7 rows into capacity 5: rows 2..6 survive
    assert len(buf) == 5 and buf.num_added_lifetime == 7
    assert sorted(buf.column_view("a").tolist()) == [2, 3, 4, 5, 6]
    assert buf.latest(3)["a"].tolist() == [4, 5, 6]
    assert np.array_equal(buf.latest(2)["b"], [[5, -5], [6, -6]])


def test_oversized_add_keeps_last_capacity_rows():
    buf = FlatReplayBuffer(4, {"a": (), "b": (2,)})
    buf.add(_rows(0, 10))
    assert buf.latest(4)["a"].tolist() == [6, 7, 8, 9]


def test_missing_column_rejected():
    buf = FlatReplayBuffer(4, {"a": (), "b": (2,)})
    with pytest.raises(KeyError):
        buf.add({"a": np.zeros(2)})


def test_state_round_trip_resumes_sampling_exactly():
    buf = FlatReplayBuffer(6, {"a": (), "b": (2,)}, seed=1)
    buf.add(_rows(0, 9))
    buf.sample(4)
    state = buf.get_state()
    expected = [buf.sample(5)["a"].tolist() for _ in range(3)]
    other = FlatReplayBuffer(1, {"a": ()})
    other.set_state(state)
    assert [other.sample(5)["a"].tolist() for _ in range(3)] == expected
    assert other.latest(6)["a"].tolist() == [3, 4, 5, 6, 7, 8]
    other.add(_rows(100, 1))  # writing continues at the right ring position
    assert other.latest(2)["a"].tolist() == [8, 100]
