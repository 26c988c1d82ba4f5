"""The report layer: the look of every figure (`style`), figures (`plots`, `world_plots`,
`figures`), the paper's tables (`markdown`), the notebook executor (`notebooks`), the
benchmark (`bench`) and the reproduction check (`compare`, the rule; `verify`, what
``make verify`` runs).  Nothing here can change a number in a result file
(`bbn.io.is_report_only`)."""
