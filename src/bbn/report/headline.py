"""The headline tables: every claim's verdict under the co-primary readings, with its seed stability, the
pooled runs and the other worlds; the alternative readings; the rule changes; the size of each change.
Each builder returns header and rows (plain strings), rendered by `markdown_table` (the README, the
report and ``paper/claims.md`` quote the same rows)."""

from __future__ import annotations

from typing import Any, Sequence

import pandas as pd

from ..analysis.stability_tables import CLAIM_PART, Stability
from ..analysis.verdicts import CLAIMS, ROBUSTNESS_CLAIM

__all__ = [
    "Table",
    "markdown_table",
    "headline_table",
    "bbn_ns_table",
    "readings_table",
    "rule_change_table",
    "change_size_markdown",
    "READINGS",
]

Table = tuple[list[str], list[list[str]]]

#: The alternative readings the headline shows: (label, column of the stability study, role, claims).
READINGS: tuple[tuple[str, str, str, tuple[str, ...]], ...] = (
    ("C1 from step 1000 on", "default", "reading (from step 1000 on)", ("C1",)),
    ("C4 to a common threshold", "default", "reading (common threshold)", ("C4",)),
    ("C7 on the reward's variance alone", "default", "reading (reward variance)", ("C7",)),
    ("L1 error over the visited pairs only (M3)", "l1-visited-pairs", "primary", ("C2", "C4", "C6", "C7")),
    ("paired tests", "paired", "primary", ("C1", "C2", "C3", "C4", "C5", "C6", "C7")),
)


def markdown_table(table: Table) -> list[str]:
    header, rows = table
    esc = lambda s: str(s).replace("|", "\\|")  # noqa: E731
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return out + ["| " + " | ".join(esc(c) for c in row) + " |" for row in rows]


def _blocks(r) -> str:
    return f"{r['k']} of {r['n']} [{r['ci_low']:.2f}, {r['ci_high']:.2f}]"


def _row(stab: Stability, column: str, claim: str, role: str) -> Any:
    rows = stab.rows(column)
    sel = rows[(rows["claim"] == claim) & (rows["role"] == role)]
    return None if sel.empty else sel.iloc[0]


def _cell(stab: Stability, column: str, claim: str, role: str = "primary") -> str:
    """``verdict (k of 10; pooled: verdict)`` of a claim row in a column (a pandas row, or None)."""
    r = _row(stab, column, claim, role)
    if r is None:
        return "-"
    return f"{r['published']} ({r['k']} of {r['n']}; pooled {r['pooled']})"


def _verdict(r) -> str:
    return f"**{r['published']}**" + (" (**seed-fragile**)" if r["fragile"] else "")


def headline_table(stab: Stability, c8: tuple[str, str]) -> Table:
    """One row per claim: the default data (published verdict, seed blocks with their 95% interval, the
    200 pooled runs, the other worlds' random-effects verdict), setting ii as a swap between states and
    the baselines under the replication's conventions; C8 last (the paper's stated goal)."""
    header = [
        "claim (paper, section 5)",
        "verdict",
        "seed blocks giving it [95% CI]",
        "200 runs pooled",
        "other worlds (random effects)",
        "setting ii as a swap between states",
        "baselines as in Re23's code",
    ]
    re = stab.worlds_random_effects()
    re = re[(re["role"] == "primary") & (re["part"] == CLAIM_PART)].set_index("claim")["verdict"]
    rows = []
    for c in CLAIMS:
        r = _row(stab, "default", c.id, "primary")
        swap = _cell(stab, "swap-states", c.id) if c.setting == "single-change" else "-"
        rows.append(
            [
                f"{c.id} {c.setting}: {c.quote}",
                _verdict(r),
                _blocks(r),
                r["pooled"],
                re.get(c.id, "-"),
                swap,
                _cell(stab, "re23-baselines", c.id),
            ]
        )
    rows.append(
        [
            f"{ROBUSTNESS_CLAIM.id} all settings: robustness to the hyper-parameters (the stated goal)",
            f"**{c8[0]}**",
            "decided from the sweeps",
            "-",
            "-",
            "-",
            "-",
        ]
    )
    return header, rows


def bbn_ns_table(stab: Stability) -> Table:
    """The non-stationary claims for BBN-ns (eq. 6), in the same columns as `headline_table`."""
    header = [
        "claim",
        "verdict (BBN-ns)",
        "seed blocks giving it [95% CI]",
        "200 runs pooled",
        "setting ii as a swap between states",
        "baselines as in Re23's code",
    ]
    role = "secondary (variant bbn-ns)"
    rows = []
    for c in CLAIMS:
        if "bbn-ns" not in c.variants:
            continue
        r = _row(stab, "default", c.id, role)
        swap = _cell(stab, "swap-states", c.id, role) if c.setting == "single-change" else "-"
        rows.append(
            [
                f"{c.id} {c.setting}",
                _verdict(r),
                _blocks(r),
                r["pooled"],
                swap,
                _cell(stab, "re23-baselines", c.id, role),
            ]
        )
    return header, rows


def readings_table(stab: Stability) -> Table:
    """One row per (alternative reading, claim) of `READINGS`: its verdict on the published runs, its seed
    blocks and its pooled verdict, beside the claim's default verdict."""
    header = [
        "reading",
        "claim",
        "default verdict",
        "verdict under the reading",
        "seed blocks giving it [95% CI]",
        "200 runs pooled",
    ]
    rows = []
    for label, column, role, claims in READINGS:
        if column not in stab.columns():
            continue
        for claim in claims:
            r, d = _row(stab, column, claim, role), _row(stab, "default", claim, "primary")
            if r is None:
                continue
            rows.append([label, claim, d["published"], _verdict(r), _blocks(r), r["pooled"]])
    return header, rows


def rule_change_table(versions: Sequence[tuple[str, dict[str, str]]]) -> Table:
    """Claims x rule versions: `versions` holds (label, {claim: verdict}) in order, the first version
    first; a cell that differs from the column before it is in bold."""
    header = ["claim", *(label for label, _ in versions)]
    ids = [c.id for c in CLAIMS] + [ROBUSTNESS_CLAIM.id]
    rows = []
    for cid in ids:
        cells, before = [cid], None
        for _, verdicts in versions:
            v = verdicts.get(cid, "-")
            cells.append(f"**{v}**" if before is not None and v != before else v)
            before = v
        rows.append(cells)
    return header, rows


def change_size_markdown(df: pd.DataFrame, agents: Sequence[str], labels: dict[str, str]) -> Table:
    """The change sizes of `bbn.analysis.changes.change_size_table` as a table (`labels`: agent display names)."""
    header = [
        "schedule",
        "experiment",
        "changes per run",
        "mean L1 of a change, all pairs (x setting ii)",
        "over the changed pairs (x setting ii)",
        *(f"jump of {labels.get(a, a)}'s error" for a in agents),
    ]
    rows = []
    for r in df.to_dict("records"):
        rows.append(
            [
                r["schedule"],
                r["experiment"],
                f"{r['changes']:g}",
                f"{r['l1_all']:.3f} ({r['ratio_all']:.2f})",
                f"{r['l1_changed']:.2f} ({r['ratio_changed']:.2f})",
                *(f"{r[f'jump {a}']:.3f}" for a in agents),
            ]
        )
    return header, rows
