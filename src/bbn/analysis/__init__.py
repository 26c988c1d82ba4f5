"""The analysis layer: statistics (`stats`), the claims' verdicts (`claims`), parameter sweeps and
robustness (`sweeps`), sensitivity to the reading of the paper (`sensitivity`) and the
cross-validation against the independent replication (`crossval`).  Imports the engine and below."""
