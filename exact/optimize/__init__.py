"""Optimisation on exact gradients, the H-P front, and the belief DP's optimum over all controllers."""
