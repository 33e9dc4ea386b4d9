"""The learned filter (issue 19, item 3): a GRU over the whole episode on the Kalman tracker's residual, trained by supervised learning apart from the RL (docs/results/learned_filter.md)."""
