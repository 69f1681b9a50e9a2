"""One closed-loop trajectory: options, integrators, the loop's wiring, metrics, scenarios,
sampled-data control and the rollout engine."""
