"""Exact verifier-optimizer for joint control and active perception in POMDPs with temporal-logic tasks."""
