"""The analysis layer: the metric registry (`metrics`), statistics (`stats`), the claims'
verdicts (`claims`), parameter sweeps (`sweeps`) and the robustness rule on them
(`robustness`), index variants against their originals (`variants`), sensitivity to the
reading of the paper (`sensitivity`) and the cross-validation against the independent
replication (`crossval`).  Imports the engine and below; returns tables, which `bbn.report`
renders."""
