"""The paper's equations: fractional powers, fuzzy systems, the backstepping
controller, adaptive laws, observers and Theorem 1."""
