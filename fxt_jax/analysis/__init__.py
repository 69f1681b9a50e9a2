"""Many trajectories: initial-state sampling, the sharded batch driver, statistics,
the verdict on the fixed-time claim, Monte-Carlo and side-by-side comparison."""
