"""The learned filter (issue 19, item 3): a GRU over the whole episode on the Kalman tracker's residual, trained by supervised learning apart from the RL (docs/results/learned_filter.md)."""

#: where ``depoint filter train`` caches its data by default, and where the gate reads its validation set
#: if present (here, not in a submodule: the CLI's parser and the gate both name it, and the parser must not
#: import torch)
DEFAULT_CACHE = "runs/learned_filter_cache"
