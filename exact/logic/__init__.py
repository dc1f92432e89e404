"""The task: DFAs over 2^AP with final and secret states, guards, and LTLf formulas translated to DFAs."""
