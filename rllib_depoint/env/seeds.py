"""The three disjoint ranges of episode seeds: training, validation and test.

An episode seed fixes everything random in one episode (``BatchedDepointEnv``: the UAV starts, the
de-pointing motion, the probe noise, the position and level errors, each from its own stream), so two
controllers or estimators run on the same episode seed meet exactly the same de-pointing trajectory and
the same noise draws.

* training: what training envs draw their episode seeds from (a generator seeded by the run's seed);
* validation: everything that is tuned or selected (filter gains, the window clip, checkpoints, sweep
  metrics) is scored here;
* test: used once, for the reported tables (Table I, ``depoint evaluate``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import UserInputError


@dataclass(frozen=True)
class SeedRange:
    name: str
    start: int
    stop: int

    def seeds(self, n: int, offset: int = 0) -> np.ndarray:
        """Episode seeds ``start + offset .. start + offset + n - 1``; raises if they leave the range."""
        first = self.start + int(offset)
        if offset < 0 or first + int(n) > self.stop:
            raise UserInputError(f"{n} {self.name} episodes from offset {offset} leave the {self.name} seed range "
                                 f"[{self.start}, {self.stop})")
        return np.arange(first, first + int(n), dtype=np.int64)

    def __contains__(self, seed: int) -> bool:
        return self.start <= int(seed) < self.stop


#: where each range starts; each ends where the next begins, the last at SEED_STOP
TRAINING_SEED_START = 0
TEST_SEED_START = 10_000_000
VALIDATION_SEED_START = 20_000_000
SEED_STOP = 30_000_000

TRAINING = SeedRange("training", TRAINING_SEED_START, TEST_SEED_START)
TEST = SeedRange("test", TEST_SEED_START, VALIDATION_SEED_START)
VALIDATION = SeedRange("validation", VALIDATION_SEED_START, SEED_STOP)
SPLITS = {r.name: r for r in (TRAINING, VALIDATION, TEST)}


def split(name: str) -> SeedRange:
    if name not in SPLITS:
        raise UserInputError(f"unknown episode split {name!r}; allowed: {', '.join(SPLITS)}")
    return SPLITS[name]


def split_of(seed: int) -> str:
    """The name of the range an episode seed belongs to."""
    for r in SPLITS.values():
        if seed in r:
            return r.name
    raise UserInputError(f"episode seed {seed} lies in no seed range (allowed: [{TRAINING_SEED_START}, {SEED_STOP}))")
