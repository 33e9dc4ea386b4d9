"""Flat transition ring buffer (numpy), the algorithm's replay memory.

Why not RLlib's EpisodeReplayBuffer: sampling 256 single-step transitions from episode objects and
running them through the learner connector costs 10-100x a TD3 gradient step.  Here episodes are
converted to rows once (``episodes.py``) and a minibatch is one fancy-index per column.

The buffer and its sampling RNG are part of the algorithm's checkpoint state (``get_state``), so a
restored run draws exactly the minibatches the original run would have drawn.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np


class FlatReplayBuffer:
    """Fixed-capacity ring buffer of named float32 columns, sampled uniformly with its own RNG."""

    def __init__(self, capacity: int, columns: Mapping[str, tuple[int, ...]], seed: int | None = None):
        self.capacity = int(capacity)
        self.shapes = {k: tuple(v) for k, v in columns.items()}
        self._data = {k: np.zeros((self.capacity, *s), np.float32) for k, s in self.shapes.items()}
        # each row's lifetime index (the n-th row ever added): with its slot it names the row's content, so a
        # learner can cache what it computes per row (state_cache.py) and see when a slot was overwritten
        self._row_ids = np.full(self.capacity, -1, np.int64)
        self._next = 0  # next write position
        self._size = 0
        self.rng = np.random.Generator(np.random.PCG64(seed))
        self.num_added_lifetime = 0

    def __len__(self) -> int:
        return self._size

    def add(self, rows: Mapping[str, np.ndarray]) -> None:
        """Append n rows (every column must be given, leading dim n); overwrites the oldest when full."""
        n = len(next(iter(rows.values())))
        if n == 0:
            return
        missing = set(self.shapes) - set(rows)
        if missing:
            raise KeyError(f"rows lack columns {sorted(missing)}")
        if n > self.capacity:  # only the newest `capacity` rows can survive anyway
            rows = {k: v[-self.capacity :] for k, v in rows.items()}
            n = self.capacity
        idx = (self._next + np.arange(n)) % self.capacity
        for k, arr in self._data.items():
            arr[idx] = np.asarray(rows[k], np.float32).reshape(n, *self.shapes[k])
        self._row_ids[idx] = self.num_added_lifetime + np.arange(n)
        self._next = int((self._next + n) % self.capacity)
        self._size = min(self._size + n, self.capacity)
        self.num_added_lifetime += n

    def sample_indices(self, n: int) -> np.ndarray:
        return self.rng.integers(0, self._size, size=n)

    def _filled(self) -> np.ndarray:
        """Indices of the filled rows, oldest first."""
        return (self._next - self._size + np.arange(self._size)) % self.capacity

    def sample_indices_where(self, n: int, column: str, value: float) -> np.ndarray:
        """Uniform indices over the rows whose ``column`` equals ``value``."""
        pool = self._filled()[self._data[column][self._filled()] == value]
        if pool.size == 0:
            raise ValueError(f"no rows with {column} == {value}")
        return pool[self.rng.integers(0, pool.size, size=n)]

    def latest_where(self, n: int, column: str, value: float) -> dict[str, np.ndarray]:
        """The ``n`` most recent rows whose ``column`` equals ``value``, oldest first."""
        idx = self._filled()
        idx = idx[self._data[column][idx] == value][-int(n):]
        return self.gather(idx)

    def gather(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {k: arr[idx] for k, arr in self._data.items()}

    def sample(self, n: int) -> dict[str, np.ndarray]:
        return self.gather(self.sample_indices(n))

    def sample_with_ids(self, n: int) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """``sample(n)`` (the same draws) with each row's slot and lifetime index (int64, (n,) each)."""
        idx = self.sample_indices(n)
        return self.gather(idx), idx.astype(np.int64), self._row_ids[idx]

    def latest(self, n: int) -> dict[str, np.ndarray]:
        """The n most recently added rows (the GRU's 'last episode' training set), oldest first."""
        n = min(int(n), self._size)
        idx = (self._next - n + np.arange(n)) % self.capacity
        return self.gather(idx)

    def column_view(self, name: str) -> np.ndarray:
        """The filled part of one column (no copy when the ring has not wrapped)."""
        if self._size < self.capacity:
            return self._data[name][: self._size]
        return self._data[name]

    # --- checkpointing --------------------------------------------------------------------------------
    def get_state(self) -> dict:
        # Stored in ring order, oldest first, so the restored buffer can use any capacity >= size.
        n = self._size
        idx = (self._next - n + np.arange(n)) % self.capacity
        return {
            "capacity": self.capacity,
            "shapes": self.shapes,
            "data": {k: arr[idx].copy() for k, arr in self._data.items()},
            "rng": self.rng.bit_generator.state,
            "num_added_lifetime": self.num_added_lifetime,
        }

    def set_state(self, state: dict) -> None:
        self.__init__(state["capacity"], state["shapes"])
        data = state["data"]
        n = len(next(iter(data.values()))) if data else 0
        for k, arr in self._data.items():
            arr[:n] = data[k]
        self._size = n
        self._next = n % self.capacity
        self.rng.bit_generator.state = state["rng"]
        self.num_added_lifetime = int(state["num_added_lifetime"])
        self._row_ids[:n] = self.num_added_lifetime - n + np.arange(n)  # oldest first: the last n added
