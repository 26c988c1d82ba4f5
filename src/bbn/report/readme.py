"""The README's verdict table, generated from the data (``tests/test_readme.py`` checks that the
README holds exactly this table): each claim's published verdict (20 runs, root seed 0), how many
of the 10 seed blocks of the runs and of the 10 other worlds give it, the verdict of all 200 runs
pooled, and the mark **seed-fragile** where fewer than 8 of 10 seed blocks agree.

``python -m bbn.report.readme [DATA_DIR]`` prints it.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .. import io
from ..analysis.claims import decide_robustness
from ..analysis.stability_tables import load_stability
from ..analysis.verdicts import CLAIMS

__all__ = ["verdict_table", "main"]

_HEAD = ("claim (paper, section 5)", "verdict", "seed blocks giving it", "other worlds giving it", "200 runs pooled")


def verdict_table(data_dir: Path | None = None) -> str:
    """The markdown table of the primary verdicts in `data_dir` (default: the project's ``data/``);
    ValueError naming the command when the stability study has not been run there."""
    data_dir = io.paths().data if data_dir is None else Path(data_dir)
    stability = load_stability(data_dir)
    if stability is None:
        raise ValueError(f"no stability study in {data_dir}: run `python -m bbn data stability`")
    primary = stability.primary()
    rows = []
    for claim in CLAIMS:
        r = primary.loc[claim.id]
        verdict = f"**{r['published']}**" + (" (**seed-fragile**)" if r["seed_fragile"] else "")
        rows.append(
            (
                f"{claim.id} {claim.setting}: {claim.quote}",
                verdict,
                f"{r['seeds_k']} of {r['n_seeds']} ({r['seeds']})",
                f"{r['worlds_k']} of {r['n_worlds']} ({r['worlds']})",
                str(r["pooled"]),
            )
        )
    c8, statistic = decide_robustness(data_dir)
    rows.append(
        (
            "C8 all settings: BBN is robust to its hyper-parameters (its stated goal)",
            f"**{c8}**",
            "not studied (decided from the sweeps)",
            "not studied",
            "-",
        )
    )
    lines = ["| " + " | ".join(_HEAD) + " |", "|" + "---|" * len(_HEAD)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    try:
        print(verdict_table(Path(args[0]) if args else None), end="")
    except ValueError as exc:
        print(f"bbn: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
