"""The README's verdict tables, generated from the data (``tests/test_readme.py`` checks that the
README holds exactly these tables): each claim's published verdict (20 runs, root seed 0) under the
co-primary readings, with its seed blocks, its pooled and other-worlds verdicts, and the mark
**seed-fragile** where fewer than 8 of 10 seed blocks agree; then the alternative readings.

``python -m bbn.report.readme [DATA_DIR]`` prints it.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .. import io
from ..analysis.claims import decide_robustness
from ..analysis.stability_tables import load_stability
from .headline import headline_table, markdown_table, readings_table

__all__ = ["verdict_table", "main"]


def verdict_table(data_dir: Path | None = None) -> str:
    """The markdown of the README's verdict tables in `data_dir` (default: the project's ``data/``): every
    claim under the co-primary readings (`bbn.report.headline.headline_table`), then the alternative
    readings (`readings_table`); ValueError naming the command when the stability study has not been
    run there."""
    data_dir = io.paths().data if data_dir is None else Path(data_dir)
    stability = load_stability(data_dir)
    if stability is None:
        raise ValueError(f"no stability study in {data_dir}: run `python -m bbn data stability`")
    lines = markdown_table(headline_table(stability, decide_robustness(data_dir)))
    lines += ["", *markdown_table(readings_table(stability))]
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
