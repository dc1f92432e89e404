"""The engines: exact H, P and gradients (tree, merged graph, per call, rational, symbolic, bounded,
distributed) and the Monte-Carlo estimators checked against them."""
