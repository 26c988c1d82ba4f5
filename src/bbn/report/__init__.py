"""The report layer: the look of every figure (`style`), figures (`plots`, `world_plots`,
`figures`), the paper's tables (`markdown`), the notebook executor (`notebooks`), the
benchmark (`bench`) and the reproduction check (`compare`, the rule; `verify`, what
``make verify`` runs).  No computation of a result imports this layer (the KL-UCB speed step
excepted, which times `bench`), so its modules are outside the engine hashes (`bbn.io.source_hash`)."""
