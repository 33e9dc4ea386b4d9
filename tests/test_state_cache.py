"""S-hat cached per replay-buffer row (policies/state_cache.py) and the buffer's row identities."""

import numpy as np
import torch

from rllib_depoint.policies.buffer import FlatReplayBuffer
from rllib_depoint.policies.state_cache import EstimatedStateCache

CALLS = []


def compute(obs, next_obs):
    """A stand-in for the GRU + featurizer: any deterministic per-row function; counts the rows it sees."""
    CALLS.append(obs.shape[0])
    return obs.sum(-1, keepdim=True) * torch.ones(1, 3), next_obs.prod(-1, keepdim=True) * torch.ones(1, 3)


def rows(slots, ids):
    g = torch.Generator().manual_seed(0)
    table = torch.rand(100, 1000, 4, generator=g)  # (lifetime id, slot) -> a row's content
    return table[ids % 100, slots % 1000], table[(ids + 1) % 100, slots % 1000]


def test_served_rows_equal_the_computed_ones_and_each_row_is_computed_once_per_key():
    cache = EstimatedStateCache()
    slots = torch.tensor([3, 7, 3, 500, 7])
    ids = torch.tensor([13, 17, 13, 50, 17])
    obs, nxt = rows(slots, ids)
    CALLS.clear()
    s, s2 = cache.states((0, 0), slots, ids, obs, nxt, compute)
    ref = compute(obs, nxt)
    torch.testing.assert_close(s, ref[0]), torch.testing.assert_close(s2, ref[1])
    assert CALLS[0] == 5  # an empty cache computes all (duplicates in one draw included)
    CALLS.clear()
    s, s2 = cache.states((0, 0), slots[:2], ids[:2], obs[:2], nxt[:2], compute)
    assert CALLS == [] and torch.equal(s, ref[0][:2])  # held: nothing computed
    # a slot overwritten by a newer row (another lifetime id) is computed again, the others are served
    ids2 = torch.tensor([13, 1017])
    obs2, nxt2 = rows(slots[:2], ids2)
    s, _ = cache.states((0, 0), slots[:2], ids2, obs2, nxt2, compute)
    assert CALLS == [1] and torch.equal(s, compute(obs2, nxt2)[0])
    # a new key (the next iteration, or a newly accepted GRU) computes everything again
    CALLS.clear()
    cache.states((0, 1), slots[:2], ids2, obs2, nxt2, compute)
    assert CALLS == [2] and cache.computed == 5 + 1 + 2 and cache.served == 5 + 2 + 2 + 2


def test_a_slot_beyond_the_reserved_size_grows_the_cache_and_keeps_what_it_holds():
    cache = EstimatedStateCache()
    a = torch.tensor([1, 2])
    cache.states("k", a, a, *rows(a, a), compute)
    far = torch.tensor([5000])
    cache.states("k", far, far, *rows(far, far), compute)
    CALLS.clear()
    cache.states("k", a, a, *rows(a, a), compute)
    assert CALLS == []


def test_buffer_ids_name_each_rows_lifetime_index_across_the_ring_and_a_restore():
    buf = FlatReplayBuffer(5, {"x": (1,)}, seed=0)
    for start in (0, 3, 6):  # 9 rows into 5 slots: the ring wraps
        buf.add({"x": np.arange(start, start + 3, dtype=np.float32)[:, None]})
    twin = FlatReplayBuffer(5, {"x": (1,)}, seed=0)
    twin.set_state(buf.get_state())
    for b in (buf, twin):
        got, slots, ids = b.sample_with_ids(64)
        assert np.array_equal(got["x"][:, 0], ids.astype(np.float32))  # row content x = its lifetime index
        assert set(ids) <= set(range(4, 9)) and slots.dtype == np.int64
    # the same draws as sample(): the RNG is untouched by the ids
    a, b = FlatReplayBuffer(5, {"x": (1,)}, seed=1), FlatReplayBuffer(5, {"x": (1,)}, seed=1)
    for x in (a, b):
        x.add({"x": np.arange(5, dtype=np.float32)[:, None]})
    assert np.array_equal(a.sample(20)["x"], b.sample_with_ids(20)[0]["x"])
