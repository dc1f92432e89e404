"""Models of other tools: PRISM and DRN through stormpy (:mod:`.storm`), Cassandra's ``.pomdp`` (:mod:`.cassandra`), and
the exact conversion of their emission on arrival to ours (:mod:`.arrival`); docs/real-models.md."""
