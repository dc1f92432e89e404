"""The paper's experiment: its reproduction and its figures."""
