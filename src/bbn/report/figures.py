"""Figures of the analysis layer's results: the claims' forest plot, the verdict grids of the
sensitivity analysis and the C map, the sweep heatmaps.  Each returns a
`matplotlib.figure.Figure` (not in pyplot; save with `bbn.report.plots.save_figure`)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Mapping, Sequence, cast

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import NullFormatter
from scipy import stats as st

from ..analysis import crossval
from ..analysis.claims import ClaimResult
from ..analysis.metrics import METRIC_REGISTRY
from ..analysis.robustness import VERDICT_METRICS
from ..analysis.sensitivity import verdict_cell
from ..analysis.sweep_files import SweepResult
from ..analysis.verdicts import PENDING, VERDICTS
from ..engine.config import EXPERIMENTS
from .style import agent_style, style, wrap_text

__all__ = [
    "VERDICT_COLORS",
    "FOREST_MARKS",
    "forest_figure",
    "verdict_grid_figure",
    "c_map_figure",
    "plot_heatmap",
    "heatmap_figure",
    "crossval_figure",
    "scaling_figure",
]


# --- figures --------------------------------------------------------------------------------------
#: Verdict colours (Okabe & Ito's colour-blind-safe palette, as `bbn.report.plots`).
VERDICT_COLORS = {
    "supported": "#009E73",
    "not supported": "#56B4E9",
    "contradicted": "#D55E00",
    "inconclusive": "#BBBBBB",
    PENDING: "#FFFFFF",
}


#: The right-margin marks of the forest plot: what a part claims of BBN against its baseline.
FOREST_MARKS = {"better": (">", "BBN better"), "worse": ("<", "BBN worse"), "not worse": ("≥", "BBN not worse")}


def forest_figure(results: Sequence[ClaimResult], roles: Sequence[str] = ("primary",), c8: pd.DataFrame | None = None):
    """Forest plot of every part of the rows with a role in `roles`, and of C8 (a `Figure`, not in pyplot).

    One convention, stated on the axis: x is the standardised difference d/SD = d / pooled SD (not δ:
    δ is eq. 6's discount), where
    d = mean(BBN) - mean(baseline) as in paper/claims.md, multiplied by -1 for a metric where lower
    is better (an error, a time, a spread), so that right = BBN better on every row; its 95% BCa CI
    likewise.  The right margin shows what the claim expects (`FOREST_MARKS`, keyed in the legend);
    the dashed lines are +-MDE (as a d/SD); colour = the part's verdict.  `c8`
    (`bbn.analysis.sensitivity.decide_c8`) adds C8 below, on its own scale: BBN's local ratio per
    setting and metric under each yardstick (robust below 1).
    """
    items = [(r, pr) for r in results if r.role in roles for pr in r.parts]
    has_c8 = c8 is not None and not c8.empty
    with style():
        n8 = len(cast(Any, c8)) if has_c8 else 0  # has_c8: not None
        fig = Figure(figsize=(8.6, 0.26 * len(items) + 0.2 * n8 + 2.2 + (0.9 if has_c8 else 0.0)))
        grid = fig.add_gridspec(2 if has_c8 else 1, 1, height_ratios=[len(items) + 2, n8 + 3] if has_c8 else [1])
        ax = fig.add_subplot(grid[0])
        for y, (r, pr) in enumerate(items):
            m, row = METRIC_REGISTRY[pr.part.metric], pr.row
            good = 1.0 if m.higher_is_better else -1.0
            sd = row["sd_pooled"] if row["sd_pooled"] > 0 else np.nan
            lo, hi = sorted((good * row["ci_low"] / sd, good * row["ci_high"] / sd))
            col = VERDICT_COLORS[pr.verdict]
            ax.plot([lo, hi], [y, y], color=col, lw=2.2, solid_capstyle="butt")
            ax.plot([good * row["diff"] / sd], [y], "o", color=col, ms=4.5, mec="black", mew=0.4)
            ax.text(
                1.01, y, FOREST_MARKS[pr.part.relation][0], transform=ax.get_yaxis_transform(), va="center", fontsize=8
            )
        if items:
            mde = items[0][1].row["mde_d"]
            for v in (-mde, mde):
                ax.axvline(v, color="0.5", ls="--", lw=0.8)
        ax.axvline(0, color="black", lw=0.8)
        ax.set_yticks(range(len(items)))
        ax.set_yticklabels(
            [
                f"{r.claim.id} {agent_style(pr.variant).label} vs {agent_style(pr.part.baseline).label}"
                f" · {pr.part.metric}"
                for r, pr in items
            ],
            fontsize=7,
        )
        ax.set_ylim(len(items) - 0.5, -0.5)
        ax.grid(axis="y", visible=False)
        ax.set_xlabel(
            "standardised difference d/SD = d / pooled SD, signed so that right = BBN better\n"
            "(d = mean(BBN) − mean(baseline), × −1 for errors, times and spreads); bar: 95% BCa CI; "
            "dashed: ± MDE",
            fontsize=8,
        )
        handles = [Line2D([], [], color=VERDICT_COLORS[v], lw=2.2, label=v) for v in VERDICTS]
        ax.legend(
            handles=handles,
            fontsize=7,
            loc="upper left",
            bbox_to_anchor=(1.05, 1.0),
            title="part verdict",
            title_fontsize=7,
        )
        key = "\n".join(f"{mark}   {words}" for mark, words in FOREST_MARKS.values())
        ax.text(
            1.06,
            0.80,
            f"right margin: what the\nclaim expects\n{key}",
            transform=ax.transAxes,
            fontsize=7,
            va="top",
            linespacing=1.5,
        )
        ax.set_title(
            "Claims of section 5: every part of every claim (C1–C7 here, C8 below)"
            if has_c8
            else "Claims of section 5: every part of C1–C7",
            fontsize=9,
        )
        if has_c8:
            _c8_panel(fig.add_subplot(grid[1]), c8)
        fig.tight_layout()
    return fig


def _c8_panel(ax: Axes, c8: pd.DataFrame) -> None:
    """C8 in the forest figure: BBN's local ratio of each (yardstick, metric, setting), coloured by the
    part's verdict; a filled dot for the rule's yardstick, an open one for each alternative."""
    labels = []
    for y, r in enumerate(c8.itertuples()):
        default = r.yardstick == c8["yardstick"].iloc[0]
        col = VERDICT_COLORS[r.part_verdict]
        ax.plot(
            [r.local_ratio],
            [y],
            "o",
            ms=5.5,
            color=col,
            mec=col if default else col,
            mfc=col if default else "white",
            mew=1.4,
        )
        labels.append(f"C8 BBN · {r.metric} · {r.setting}" + ("" if default else " (+ ε-greedy)"))
    ax.axvline(1.0, color="black", lw=0.8)
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    ax.set_ylim(len(labels) - 0.5, -0.5)
    ax.grid(axis="y", visible=False)
    ax.set_xlim(0, max(1.5, float(np.nanmax(c8["local_ratio"])) * 1.1))
    yardsticks = list(dict.fromkeys(c8["yardstick"]))
    handles = [
        Line2D([], [], ls="none", marker="o", color="0.3", mfc="0.3" if k == 0 else "white", label=lab)
        for k, lab in enumerate(f"yardstick: {y}" for y in yardsticks)
    ]
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.05, 1.0))
    verdicts = ", ".join(f"{y}: {v}" for y, v in c8.groupby("yardstick", sort=False)["verdict"].first().items())
    ax.set_xlabel(
        "C8: BBN's local ratio = local spread (C and γ halved or doubled) / between-agent gap;"
        f" below 1: robust\nC8 verdict: {verdicts}",
        fontsize=8,
    )


def _parts_key(long: pd.DataFrame, keys: Sequence[tuple[str, str]]) -> list[str]:
    """One line per claim: its parts in the order of the cell codes (paper/claims.md), e.g.
    ``C7: spread_cum_reward_final vs ζ-R-Max, ζ-EB, ε-greedy; then spread_l1_final vs the same``."""
    first = long[long["alternative"] == long["alternative"].iloc[0]]
    lines = []
    for claim in dict.fromkeys(c for c, _ in keys):
        variant = next(v for c, v in keys if c == claim)
        parts = first[(first["claim"] == claim) & (first["variant"] == variant)]
        groups: dict[str, list[str]] = {}
        for r in parts.itertuples():
            groups.setdefault(r.metric, []).append(agent_style(r.baseline).label)
        bits = [f"{m} vs {', '.join(b)}" for m, b in groups.items()]
        same = len({tuple(b) for b in groups.values()}) == 1 and len(bits) > 1
        lines.append(
            f"{claim}: "
            + (
                bits[0] + "; then " + "; then ".join(f"{m} vs the same" for m in list(groups)[1:])
                if same
                else "; ".join(bits)
            )
        )
    return lines


def _ink(rgba: Sequence[float]) -> str:
    """Text colour that reads on a cell of colour `rgba` (over white): black on pale, white on dark."""
    r, g, b, a = rgba
    lum = sum(w * (a * c + 1.0 - a) for w, c in zip((0.299, 0.587, 0.114), (r, g, b)))
    return "white" if lum < 0.5 else ("black" if a == 1.0 else "0.2")


def verdict_grid_figure(long: pd.DataFrame, title: str | None = None):
    """Heatmap-like grid of the verdicts (a `Figure`): rows (claim, BBN), columns the alternatives;
    colour = the claim's verdict, text = its parts' codes (white on dark cells, black on pale ones);
    pale = the alternative does not touch the row.  A key under the grid says which letter is
    which part and what S, N, I and C mean."""
    keys = list(dict.fromkeys(zip(long["claim"], long["variant"])))
    labels = list(dict.fromkeys(long["alternative"]))
    key = _parts_key(long, keys)
    with style():
        fig = Figure(figsize=(0.95 * len(labels) + 3.2, 0.36 * len(keys) + 2.3 + 0.17 * len(key)))
        grid = fig.add_gridspec(2, 1, height_ratios=[0.36 * len(keys) + 1.2, 0.17 * len(key) + 0.45])
        ax = fig.add_subplot(grid[0])
        img = np.ones((len(keys), len(labels), 4))
        for i, (claim, variant) in enumerate(keys):
            for j, lab in enumerate(labels):
                text, affected = verdict_cell(long, lab, claim, variant)
                verdict, codes = text.split(" (")
                img[i, j] = to_rgba(VERDICT_COLORS[verdict], 1.0 if affected else 0.25)
                ax.text(
                    j,
                    i,
                    codes.rstrip(")"),
                    ha="center",
                    va="center",
                    fontsize=6.5,
                    color=_ink(img[i, j]),
                    fontweight="bold" if affected else "normal",
                )
        ax.imshow(img, aspect="auto", interpolation="nearest")
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, rotation=35, ha="right", fontsize=8)
        ax.set_yticks(range(len(keys)))
        ax.set_yticklabels([f"{c} {v}" for c, v in keys], fontsize=8)
        ax.set_xticks(np.arange(-0.5, len(labels)), minor=True)
        ax.set_yticks(np.arange(-0.5, len(keys)), minor=True)
        ax.grid(False)
        ax.grid(which="minor", color="white", lw=1.5)
        ax.tick_params(which="both", length=0)
        for side in ("top", "right", "bottom", "left"):
            ax.spines[side].set_visible(False)
        handles = [Patch(color=VERDICT_COLORS[v], label=v) for v in VERDICTS]
        ax.legend(
            handles=handles,
            fontsize=7,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            title="claim verdict" + ("\n(pale: not affected)" if not long["affected"].all() else ""),
            title_fontsize=7,
        )
        ax.set_title(title or "Verdicts under each interpretation", fontsize=9)
        note = fig.add_subplot(grid[1])
        note.set_axis_off()
        text = (
            "Cell text: the verdict of each part of the claim, one letter per part, in the order of "
            "paper/claims.md: S supported, N not supported, I inconclusive, C contradicted (e.g. C7's NNINNS: "
            "reward spread vs ζ-R-Max N, vs ζ-EB N, vs ε-greedy I; L1 spread N, N, S).\n" + "\n".join(key)
        )
        note.text(
            0.0,
            1.0,
            wrap_text(text, fig.get_figwidth() - 1.0, chars_per_inch=15.5),
            transform=note.transAxes,
            va="top",
            ha="left",
            fontsize=7,
            linespacing=1.4,
        )
        fig.tight_layout()
    return fig


def c_map_figure(long: pd.DataFrame):
    """The C verdict map (a `Figure`): rows (claim, BBN), columns the C values, colour = the claim's
    verdict, text = its parts' codes (keyed under the grid)."""
    return verdict_grid_figure(long, title="Verdicts of the claims at each C of eq. 5")


def plot_heatmap(
    ax,
    result: SweepResult,
    metric: str = "cum_reward_final",
    *,
    cmap: str = "viridis",
    fmt: str = "{:.0f}",
    vmin: float | None = None,
    vmax: float | None = None,
):
    """Heatmap of the cell means of `metric` on `ax` (rows: first parameter), each cell
    annotated, the default cell outlined; returns the image (for a colorbar)."""
    sw = result.sweep
    m = result.mean(metric)
    m2 = m if m.ndim == 2 else m[:, None]
    im = ax.imshow(m2, origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
    for (i, j), v in np.ndenumerate(m2):
        r, g, b, _ = im.cmap(im.norm(v))
        dark = 0.299 * r + 0.587 * g + 0.114 * b < 0.5  # white text on dark cells
        ax.text(j, i, fmt.format(v), ha="center", va="center", fontsize=7, color="white" if dark else "black")
    ax.set_yticks(range(m2.shape[0]), [f"{v:g}" for v in sw.values[0]])
    ax.set_ylabel(sw.params[0])
    if m.ndim == 2:
        ax.set_xticks(range(m2.shape[1]), [f"{v:g}" for v in sw.values[1]])
        ax.set_xlabel(sw.params[1])
    else:
        ax.set_xticks([])
    d = [0 if i is None else i for i in sw.default_index()] + [0]
    if None not in sw.default_index():
        ax.add_patch(Rectangle((d[1] - 0.5, d[0] - 0.5), 1, 1, fill=False, edgecolor="red", linewidth=1.5))
    return im


def heatmap_figure(
    results: Sequence[SweepResult],
    agent: str,
    metrics: Sequence[str] = VERDICT_METRICS,
    *,
    title: str | None = None,
    label_size: float = 8.0,
):
    """One column per metric, one row per setting: the heatmaps of `agent`'s sweeps.

    Colour scales are shared down a column (the settings are comparable); the red box
    is the paper's values.  The figure is 3.4 in wide per metric (7.2 in for two, a
    page's text width), so its cell and tick labels (`label_size` pt, at least 8) keep
    their size in print.  Bright is better in every panel, and the colour bar under each
    column says so: the error columns use a reversed scale, drawn with the lowest error on
    the right, as the highest reward is.  Parameters are written as symbols (γ, δ, β).
    Returns a `matplotlib.figure.Figure` (save with `bbn.report.plots.save_figure`).
    """
    if not label_size >= 8:
        raise ValueError(f"`label_size` must be at least 8 (pt, for print); got {label_size}")
    symbols = {"gamma": "γ", "delta": "δ", "beta": "β", "epsilon": "ε", "zeta": "ζ"}
    by_setting = {r.sweep.experiment: r for r in results if r.sweep.agent == agent}
    settings = [e for e in EXPERIMENTS if e in by_setting]
    if not settings:
        raise ValueError(f"`agent`: no sweep of {agent!r} among the results")
    rc = {
        "xtick.labelsize": label_size,
        "ytick.labelsize": label_size,
        "axes.labelsize": label_size + 1,
        "axes.titlesize": label_size + 1,
        "font.size": label_size + 1,
    }
    with style(**rc):
        fig = Figure(
            figsize=(3.4 * len(metrics) + 0.4, 2.05 * len(settings) + 1.1 + (0.3 if title else 0.0)),
            layout="constrained",
        )
        axes = fig.subplots(len(settings), len(metrics), squeeze=False)
        for column, metric in zip(axes.T, metrics):
            means = [by_setting[e].mean(metric) for e in settings]
            vmin, vmax = min(float(m.min()) for m in means), max(float(m.max()) for m in means)
            m = METRIC_REGISTRY[metric]
            higher = m.higher_is_better
            fmt = "{:" + m.cell_fmt + "}"
            cmap = "viridis" if higher else "viridis_r"  # bright = good in every column
            for ax, e in zip(column, settings):
                im = plot_heatmap(ax, by_setting[e], metric, cmap=cmap, fmt=fmt, vmin=vmin, vmax=vmax)
                for text in ax.texts:
                    text.set_fontsize(label_size)
                ax.set_xlabel(symbols.get(ax.get_xlabel(), ax.get_xlabel()))
                ax.set_ylabel(symbols.get(ax.get_ylabel(), ax.get_ylabel()))
                ax.set_title(e, loc="left")
                ax.grid(False)
            name = m.label
            direction = (
                "higher is better (bright, right)" if higher else "lower is better (bright, right; reversed scale)"
            )
            bar = fig.colorbar(
                im, ax=list(column), location="bottom", shrink=0.9, aspect=30, label=f"{name}\n{direction}"
            )
            bar.ax.tick_params(labelsize=label_size)
            if not higher:
                bar.ax.invert_xaxis()  # the best values on the right in every colour bar
        if title:
            for name, symbol in symbols.items():  # "C x gamma" -> "C x γ" (agent names such as zeta-eb kept)
                title = re.sub(rf"(?<![\w-]){name}(?![\w-])", symbol, title)
            fig.suptitle(title, x=0.01, ha="left", fontsize=label_size + 2)
    return fig


def crossval_figure(table: pd.DataFrame, variants: Sequence[str] = ("re23", "default")):
    """Mean cumulative reward and 95% t-interval per agent: Re23's code next to ours, per variant,
    titled with the world and the number of runs."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(variants), figsize=(4.2 * len(variants), 3.8), sharey=True, layout="constrained")
    axes = np.atleast_1d(axes)
    x = np.arange(len(crossval.BASELINES))
    names = {"re23": "under Re23's conventions (--conventions re23)", "default": "under this artifact's defaults"}
    for ax, variant in zip(axes, variants):
        t = table.loc[variant].loc[list(crossval.BASELINES)]
        half_re23, half_ours = st.t.ppf(0.975, t.re23_n - 1), st.t.ppf(0.975, t.ours_n - 1)  # 95% t-intervals
        ax.errorbar(x - 0.12, t.re23, yerr=half_re23 * t.re23_se, fmt="s", color="0.35", capsize=3, label="Re23's code")
        ax.errorbar(x + 0.12, t.ours, yerr=half_ours * t.ours_se, fmt="o", color="C0", capsize=3, label="this project")
        for xi, (_, r) in zip(x, t.iterrows()):
            if r.verdict == "differs":
                ax.annotate("differs", (xi, max(r.ours, r.re23) + 60), ha="center", fontsize=7, color="C3")
        ax.set_xticks(x, [agent_style(a).label for a in crossval.BASELINES], rotation=30, ha="right")
        ax.set_title(names.get(variant, f"{variant} conventions"), fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    runs = sorted({int(n) for n in table["ours_n"]} | {int(n) for n in table["re23_n"]})
    world = Path(crossval.RE23_WORLD).stem
    axes[0].set_ylabel("cumulative reward at the last step")
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle(
        f"The five baselines against Re23's code on its world {world}: cumulative reward, mean ± 95% CI "
        f"of {' or '.join(map(str, runs))} runs",
        fontsize=10,
    )
    return fig


#: Line style and marker of each series of the scaling figure (the dense agent dashed).
_SCALING_STYLE = {
    "bbn (slot)": ("bbn", "-", "o"),
    "zeta-rmax (slot)": ("zeta-rmax", "-", "s"),
    "bbn (dense)": ("bbn", "--", "^"),
}


def scaling_figure(arrays: Mapping[str, np.ndarray], title: str) -> Figure:
    """Wall time per agent-step against S, one panel per batch size (`bbn.pipeline.run_scaling`'s
    arrays): every repeat as a dot, the medians joined, the fitted slopes in the legend, and
    slope-1 (slot BBN) and slope-2 (dense BBN) references through the largest medians."""
    series, runs, n_states = [str(s) for s in arrays["series"]], arrays["runs"], arrays["n_states"]
    fits = {
        str(k): (s, lo, hi)
        for k, s, lo, hi in zip(arrays["fit_keys"], arrays["fit_slope"], arrays["fit_low"], arrays["fit_high"])
    }
    with style():
        fig = Figure(figsize=(11, 5.6), layout="constrained")
        axes = np.atleast_1d(fig.subplots(1, len(runs), sharey=True))
        for r, (ax, n) in enumerate(zip(axes, runs)):
            for i, label in enumerate(series):
                _scaling_series(ax, label, n_states, arrays["times"][i, r], fits, int(n))
            for label, power, linestyle in (("bbn (slot)", 1, "-."), ("bbn (dense)", 2, ":")):
                t = arrays["times"][series.index(label), r]
                measured = np.isfinite(t).all(axis=1)
                S_end, t_end = n_states[measured][-1], 1e6 * np.median(t[measured][-1])
                S_ref = np.array([n_states[0], S_end], dtype=float)
                ax.plot(
                    S_ref,
                    t_end * (S_ref / S_end) ** power,
                    color="0.5",
                    linewidth=1.1,
                    linestyle=linestyle,
                    zorder=0,
                    label=f"slope {power} reference (through BBN {label.split(' ')[1]})",
                )
            sizes = n_states[np.isfinite(arrays["times"][:, r]).all(axis=2).any(axis=0)]
            ax.set(
                xscale="log",
                yscale="log",
                xlabel="number of states S (grid side squared)",
                title=f"{n} run{'s' if n > 1 else ''} (agent-steps = {n} x steps)",
            )
            ax.set_xticks(sizes, [f"{s:,}" for s in sizes], fontsize=8)
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.legend(
                fontsize=8,
                loc="upper center",
                bbox_to_anchor=(0.5, -0.16),
                ncol=1,
                title="log-log slope [95% CI]: all sizes; 3 largest sizes",
                title_fontsize=8.5,
            )
        axes[0].set_ylabel("wall time per agent-step (µs)")
        fig.suptitle(wrap_text(title, fig.get_figwidth(), chars_per_inch=10.5), fontsize=11.5)
    return fig


def _scaling_series(ax: Axes, label: str, n_states: np.ndarray, times: np.ndarray, fits: Mapping, n: int) -> None:
    agent, linestyle, marker = _SCALING_STYLE[label]
    color = agent_style(agent).color
    measured = np.isfinite(times).all(axis=1)
    S, us = n_states[measured], 1e6 * times[measured]
    ax.plot(np.repeat(S, us.shape[1]), us.ravel(), marker, color=color, alpha=0.35, markersize=4, linestyle="none")
    a, b = fits[f"{label}|{n}|all sizes"], fits[f"{label}|{n}|3 largest"]
    name = (
        f"{agent_style(agent).label} ({label.split('(')[1].rstrip(')')} layout)"  # "bbn (slot)" -> "BBN (slot layout)"
    )
    ax.plot(
        S,
        np.median(us, axis=1),
        color=color,
        linestyle=linestyle,
        marker=marker,
        markersize=5,
        label=f"{name}: {a[0]:.2f} [{a[1]:.2f}, {a[2]:.2f}]; top 3: {b[0]:.2f} [{b[1]:.2f}, {b[2]:.2f}]",
    )
