"""The analysis layer: the metric registry (`metrics`), per-run reductions of curves
(`curves`) and two-sample statistics (`stats`), the claims and their verdict rule
(`verdicts`) decided on the data (`claims`), parameter sweeps (their grids `sweep_grid`, run by `sweeps`, their files in
`sweep_files`) and the robustness rule on them (`robustness`), index variants against their
originals (`variants`), sensitivity to the reading of the paper (`alternatives`,
`sensitivity`) and the cross-validation against the independent replication (`crossval`).
Imports the engine and below; returns tables, which `bbn.report` renders."""
