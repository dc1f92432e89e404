"""Files in and out: our JSON model files (:mod:`.model_file` reads them, :mod:`.write` writes them) and policy files
(:mod:`.policy_file`); models of other tools: PRISM and DRN through stormpy (:mod:`.storm`), Cassandra's ``.pomdp``
(:mod:`.cassandra`), and the exact conversion of their emission on arrival to ours (:mod:`.arrival`);
docs/model-format.md, docs/real-models.md."""
