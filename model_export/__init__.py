"""Export of product POMDPs and induced DTMCs to PRISM / DRN and Storm cross-checks (see issue 4; not yet built)."""
