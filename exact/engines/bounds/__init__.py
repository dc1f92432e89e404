"""Certified intervals for H and P from at most N nodes a layer."""
