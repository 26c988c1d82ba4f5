"""The figure of the stability study (`bbn.analysis.stability`): how many seed blocks, and how many
other worlds, give each verdict of the primary rows.  Returns a `matplotlib.figure.Figure` (not in
pyplot; save with `bbn.report.plots.save_figure`)."""

from __future__ import annotations

from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from ..analysis.sensitivity import VERDICT_CODES
from ..analysis.stability import FRAGILE_SHARE
from ..analysis.stability_tables import CLAIM_PART, Stability, is_fragile
from ..analysis.verdicts import VERDICTS
from .figures import VERDICT_COLORS
from .plots import agent_style, style

__all__ = ["stability_figure"]


def _row_label(claim: str, part: str, several_metrics: bool, fragile: bool) -> str:
    mark = " \u2020" if fragile else ""
    if part == CLAIM_PART:
        return f"{claim}: claim{mark}"
    metric, baseline = part.split(" vs ")
    return f"vs {agent_style(baseline).label}" + (f" ({metric})" if several_metrics else "") + mark


def _panel(ax: Axes, table, n: int, title: str, xlabel: str, fragile_marks: bool) -> None:
    """Stacked bars of the verdict counts of each row of `table` (an `agreement` table, in order); the
    published verdict's segment is outlined in black and its count k written at the right."""
    for y, r in enumerate(table.itertuples()):
        left = 0
        for v in VERDICTS:
            c = r.distribution_counts.get(v, 0)
            if not c:
                continue
            pub = v == r.published
            ax.add_patch(
                Rectangle(
                    (left, y - 0.36),
                    c,
                    0.72,
                    facecolor=VERDICT_COLORS[v],
                    edgecolor="black" if pub else "white",
                    lw=1.6 if pub else 0.6,
                    zorder=3 if pub else 2,
                )
            )
            left += c
        ax.text(
            1.02,
            y,
            f"{r.k}/{n}",
            va="center",
            fontsize=7,
            transform=ax.get_yaxis_transform(),
            fontweight="bold" if (fragile_marks and r.fragile) else "normal",
        )
    ax.text(1.02, -0.7, "k/N", va="bottom", fontsize=6.5, transform=ax.get_yaxis_transform())
    ax.set_xlim(0, n)
    ax.set_xticks(range(0, n + 1))
    ax.set_ylim(len(table) - 0.5, -0.5)
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_title(title, fontsize=8.5)
    ax.grid(axis="y", visible=False)
    ax.tick_params(axis="y", length=0)


def _with_counts(table):
    """`table` with ``distribution_counts``: {verdict: count} parsed from its ``distribution`` codes."""
    back = {code: v for v, code in VERDICT_CODES.items()}
    table = table.copy()
    table["distribution_counts"] = [
        {back[c.split()[0]]: int(c.split()[1]) for c in d.split(", ")} for d in table["distribution"]
    ]
    return table


def stability_figure(stab: Stability) -> Figure:
    """Two panels over the primary rows of the claims and their parts: left, the verdicts of the seed
    blocks of the runs on the paper's world; right, the verdicts on the other worlds.  A bar counts
    the blocks (worlds) giving each verdict; the black outline marks the published verdict, and the
    number at the right is k of N, the blocks (worlds) that give it.  Left, the squares give the
    verdict with all blocks pooled; a dagger marks a seed-fragile published verdict."""
    cfg = stab.config
    pick = lambda t: _with_counts(t[t["role"] == "primary"].reset_index(drop=True))  # noqa: E731
    seeds, worlds = pick(stab.agreement("seeds")), pick(stab.agreement("worlds"))
    several = {
        c: len({p.split(" vs ")[0] for p in sub["part"] if p != CLAIM_PART}) > 1 for c, sub in seeds.groupby("claim")
    }
    labels = [_row_label(r.claim, r.part, several[r.claim], r.fragile) for r in seeds.itertuples()]
    k_min = min(k for k in range(cfg.n_seeds + 1) if not is_fragile(k, cfg.n_seeds))
    with style():
        fig = Figure(figsize=(9.5, 0.2 * len(seeds) + 2.1))
        ax_s, ax_w = fig.subplots(1, 2, sharey=True, gridspec_kw={"wspace": 0.3})
        _panel(
            ax_s,
            seeds,
            cfg.n_seeds,
            f"Seeds of the runs: the paper's world,\n{cfg.n_seeds} blocks of runs (block 0: the published runs)",
            "seed blocks giving each verdict",
            True,
        )
        _panel(
            ax_w,
            worlds,
            cfg.n_worlds,
            f"Other worlds of the same generator:\n{cfg.n_worlds} worlds (published: the paper's world)",
            "worlds giving each verdict",
            False,
        )
        right = ax_s.get_yaxis_transform()  # x in axes fraction, y in rows
        for y, r in enumerate(seeds.itertuples()):  # the pooled verdict, right of the k/N column
            if r.pooled:
                ax_s.plot(
                    [1.16],
                    [y],
                    "s",
                    ms=5,
                    color=VERDICT_COLORS[r.pooled],
                    mec="black",
                    mew=0.5,
                    clip_on=False,
                    transform=right,
                )
        ax_s.text(1.16, -0.7, "pooled", ha="center", va="bottom", fontsize=6.5, transform=right)
        ax_s.set_yticks(range(len(labels)))
        ax_s.set_yticklabels(labels, fontsize=7)
        for y, r in enumerate(seeds.itertuples()):
            if r.part == CLAIM_PART:
                ax_s.get_yticklabels()[y].set_fontweight("bold")
                for ax in (ax_s, ax_w):
                    ax.axhline(y - 0.5, color="0.6", lw=0.6)
        handles: list[Artist] = [
            Patch(facecolor=VERDICT_COLORS[v], edgecolor="white", label=f"{VERDICT_CODES[v]}: {v}") for v in VERDICTS
        ]
        handles += [
            Patch(facecolor="white", edgecolor="black", lw=1.6, label="published verdict"),
            Line2D(
                [],
                [],
                ls="none",
                marker="s",
                color="0.7",
                mec="black",
                mew=0.5,
                label=f"verdict of all {cfg.n_seeds} blocks pooled",
            ),
            Line2D(
                [],
                [],
                ls="none",
                label=f"\u2020 seed-fragile: fewer than {k_min} of {cfg.n_seeds} blocks ({FRAGILE_SHARE:.0%}) give it",
            ),
        ]
        fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=7, frameon=False, bbox_to_anchor=(0.5, 0.0))
        fig.suptitle(
            "How stable the verdicts of the primary rows are: k of N decisions give the published verdict", fontsize=9.5
        )
        fig.subplots_adjust(
            left=0.25, right=0.94, top=1 - 0.85 / fig.get_figheight(), bottom=0.95 / fig.get_figheight()
        )
    return fig
