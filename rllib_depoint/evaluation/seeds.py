"""The three disjoint ranges of episode seeds (training, validation, test): re-exported from
``rllib_depoint.env.seeds``, where they live (the env draws training episodes from them, and the env layer
may not import evaluation/: CONTRIBUTING.md). Evaluation code may import them from either module; they are
the same objects."""

from ..env.seeds import SPLITS, TEST, TRAINING, VALIDATION, SeedRange, split, split_of

__all__ = ["SPLITS", "TEST", "TRAINING", "VALIDATION", "SeedRange", "split", "split_of"]
