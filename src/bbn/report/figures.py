"""Figures of the analysis layer's results: the claims' forest plot, the verdict grids of the
sensitivity analysis and the C map, the sweep heatmaps.  Each returns a
`matplotlib.figure.Figure` (not in pyplot; save with `bbn.report.plots.save_figure`)."""

from __future__ import annotations

import re
from typing import Mapping, Sequence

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
from ..analysis.claims import PENDING, VERDICTS, ClaimResult
from ..analysis.metrics import METRICS
from ..analysis.sensitivity import _cell
from ..analysis.robustness import VERDICT_METRICS
from ..analysis.sweeps import SweepResult
from ..engine.experiments import EXPERIMENTS
from .plots import agent_style, style

__all__ = ["VERDICT_COLORS", "forest_figure", "verdict_grid_figure", "c_map_figure", "plot_heatmap", "heatmap_figure",
           "crossval_figure", "scaling_figure"]


# --- figures --------------------------------------------------------------------------------------
#: Verdict colours (Okabe & Ito's colour-blind-safe palette, as `bbn.report.plots`).
VERDICT_COLORS = {"supported": "#009E73", "not supported": "#56B4E9", "contradicted": "#D55E00",
                  "inconclusive": "#BBBBBB", PENDING: "#FFFFFF"}


def forest_figure(results: Sequence[ClaimResult], roles: Sequence[str] = ("primary",)):
    """Forest plot of every part of the rows with a role in `roles` (a `Figure`, not in pyplot).

    x is the standardized difference d / pooled SD with its 95% BCa CI likewise scaled,
    oriented so that right = BBN better (higher reward, lower error, time or spread);
    the right margin shows what the claim expects (``>`` better, ``<`` worse, ``>=`` not
    worse); the dashed lines are +-MDE (Cohen's d); colour = the part's verdict.
    """
    items = [(r, pr) for r in results if r.role in roles for pr in r.parts]
    with style():
        fig = Figure(figsize=(8.0, 0.26 * len(items) + 1.4))
        ax = fig.add_subplot()
        for y, (r, pr) in enumerate(items):
            m, row = METRICS[pr.part.metric], pr.row
            good = 1.0 if m.higher_is_better else -1.0
            sd = row["sd_pooled"] if row["sd_pooled"] > 0 else np.nan
            lo, hi = sorted((good * row["ci_low"] / sd, good * row["ci_high"] / sd))
            col = VERDICT_COLORS[pr.verdict]
            ax.plot([lo, hi], [y, y], color=col, lw=2.2, solid_capstyle="butt")
            ax.plot([good * row["diff"] / sd], [y], "o", color=col, ms=4.5, mec="black", mew=0.4)
            mark = {"better": ">", "worse": "<", "not worse": ">="}[pr.part.relation]
            ax.text(1.01, y, mark, transform=ax.get_yaxis_transform(), va="center", fontsize=8)
        if items:
            mde = items[0][1].row["mde_d"]
            for v in (-mde, mde):
                ax.axvline(v, color="0.5", ls="--", lw=0.8)
        ax.axvline(0, color="black", lw=0.8)
        ax.set_yticks(range(len(items)))
        ax.set_yticklabels([f"{r.claim.id} {agent_style(pr.variant).label} vs {agent_style(pr.part.baseline).label}"
                            f" · {pr.part.metric}"
                            for r, pr in items], fontsize=7)
        ax.set_ylim(len(items) - 0.5, -0.5)
        ax.grid(axis="y", visible=False)
        ax.set_xlabel("standardized difference d / pooled SD (95% BCa CI); right: BBN better")
        handles = [Line2D([], [], color=VERDICT_COLORS[v], lw=2.2, label=v) for v in VERDICTS]
        ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.06, 1.0),
                  title="part verdict", title_fontsize=7)
        ax.set_title("Claims of section 5: every part (right margin: what the claim expects; dashed: +-MDE)",
                     fontsize=9)
        fig.tight_layout()
    return fig

def verdict_grid_figure(long: pd.DataFrame, title: str | None = None):
    """Heatmap-like grid of the verdicts (a `Figure`): rows (claim, BBN), columns the alternatives;
    colour = the claim's verdict, text = its parts' codes; pale = the alternative does not touch the row."""
    keys = list(dict.fromkeys(zip(long["claim"], long["variant"])))
    labels = list(dict.fromkeys(long["alternative"]))
    with style():
        fig = Figure(figsize=(0.95 * len(labels) + 3.2, 0.36 * len(keys) + 1.9))
        ax = fig.add_subplot()
        img = np.ones((len(keys), len(labels), 4))
        for i, (claim, variant) in enumerate(keys):
            for j, lab in enumerate(labels):
                text, affected = _cell(long, lab, claim, variant)
                verdict, codes = text.split(" (")
                img[i, j] = to_rgba(VERDICT_COLORS[verdict], 1.0 if affected else 0.25)
                ax.text(j, i, codes.rstrip(")"), ha="center", va="center", fontsize=6.5,
                        color="black" if affected else "0.55")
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
        ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  title="claim verdict" + ("\n(pale: not affected)" if not long["affected"].all() else ""),
                  title_fontsize=7)
        ax.set_title(title or "Verdicts under each interpretation (cell text: part verdicts S/N/C/I)", fontsize=9)
        fig.tight_layout()
    return fig

def c_map_figure(long: pd.DataFrame):
    """The C verdict map (a `Figure`): rows (claim, BBN), columns the C values, colour = the claim's
    verdict, text = its parts' codes."""
    return verdict_grid_figure(long, title="Verdicts of the claims at each C of eq. 5 "
                                           "(cell text: part verdicts S/N/C/I)")

def plot_heatmap(ax, result: SweepResult, metric: str = "cum_reward_final", *, cmap: str = "viridis",
                 fmt: str = "{:.0f}", vmin: float | None = None, vmax: float | None = None):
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


def heatmap_figure(results: Sequence[SweepResult], agent: str,
                   metrics: Sequence[str] = VERDICT_METRICS, *, title: str | None = None,
                   label_size: float = 8.0):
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
    rc = {"xtick.labelsize": label_size, "ytick.labelsize": label_size, "axes.labelsize": label_size + 1,
          "axes.titlesize": label_size + 1, "font.size": label_size + 1}
    with style(**rc):
        fig = Figure(figsize=(3.4 * len(metrics) + 0.4, 2.05 * len(settings) + 1.1 + (0.3 if title else 0.0)),
                     layout="constrained")
        axes = fig.subplots(len(settings), len(metrics), squeeze=False)
        for column, metric in zip(axes.T, metrics):
            means = [by_setting[e].mean(metric) for e in settings]
            vmin, vmax = min(float(m.min()) for m in means), max(float(m.max()) for m in means)
            m = METRICS[metric]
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
            direction = ("higher is better (bright, right)" if higher else
                         "lower is better (bright, right; reversed scale)")
            bar = fig.colorbar(im, ax=list(column), location="bottom", shrink=0.9, aspect=30,
                               label=f"{name}\n{direction}")
            bar.ax.tick_params(labelsize=label_size)
            if not higher:
                bar.ax.invert_xaxis()  # the best values on the right in every colour bar
        if title:
            for name, symbol in symbols.items():  # "C x gamma" -> "C x γ" (agent names such as zeta-eb kept)
                title = re.sub(rf"(?<![\w-]){name}(?![\w-])", symbol, title)
            fig.suptitle(title, x=0.01, ha="left", fontsize=label_size + 2)
    return fig


def crossval_figure(table: pd.DataFrame, variants: Sequence[str] = ("re23", "default")):
    """Mean cumulative reward and 95% t-interval per agent: Re23's code next to ours, per variant."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(variants), figsize=(4.2 * len(variants), 3.4), sharey=True, layout="constrained")
    axes = np.atleast_1d(axes)
    x = np.arange(len(crossval.BASELINES))
    for ax, variant in zip(axes, variants):
        t = table.loc[variant].loc[list(crossval.BASELINES)]
        half_re23, half_ours = st.t.ppf(0.975, t.re23_n - 1), st.t.ppf(0.975, t.ours_n - 1)  # 95% t-intervals
        ax.errorbar(x - 0.12, t.re23, yerr=half_re23 * t.re23_se, fmt="s", color="0.35", capsize=3, label="Re23's code")
        ax.errorbar(x + 0.12, t.ours, yerr=half_ours * t.ours_se, fmt="o", color="C0", capsize=3, label="this project")
        for xi, (_, r) in zip(x, t.iterrows()):
            if r.verdict == "differs":
                ax.annotate("differs", (xi, max(r.ours, r.re23) + 60), ha="center", fontsize=7, color="C3")
        ax.set_xticks(x, [crossval.LABELS[a] for a in crossval.BASELINES], rotation=30, ha="right")
        ax.set_title(f"{variant} conventions", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("cumulative reward at step 3000")
    axes[0].legend(fontsize=7, loc="upper left")
    return fig


#: Line style and marker of each series of the scaling figure (the dense agent dashed).
_SCALING_STYLE = {"bbn (slot)": ("bbn", "-", "o"), "zeta-rmax (slot)": ("zeta-rmax", "-", "s"),
                  "bbn (dense)": ("bbn", "--", "^")}


def scaling_figure(arrays: Mapping[str, np.ndarray], title: str) -> Figure:
    """Wall time per agent-step against S, one panel per batch size (`bbn.pipeline.run_scaling`'s
    arrays): every repeat as a dot, the medians joined, the fitted slopes in the legend, and
    slope-1 (slot BBN) and slope-2 (dense BBN) references through the largest medians."""
    series, runs, n_states = [str(s) for s in arrays["series"]], arrays["runs"], arrays["n_states"]
    fits = {str(k): (s, lo, hi) for k, s, lo, hi in zip(arrays["fit_keys"], arrays["fit_slope"],
                                                         arrays["fit_low"], arrays["fit_high"])}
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
                ax.plot(S_ref, t_end * (S_ref / S_end) ** power, color="0.5", linewidth=1.1, linestyle=linestyle,
                        zorder=0, label=f"slope {power} reference")
            sizes = n_states[np.isfinite(arrays["times"][:, r]).all(axis=2).any(axis=0)]
            ax.set(xscale="log", yscale="log", xlabel="number of states S (grid side squared)",
                   title=f"{n} run{'s' if n > 1 else ''} (agent-steps = {n} x steps)")
            ax.set_xticks(sizes, [f"{s:,}" for s in sizes], fontsize=8)
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=1,
                      title="log-log slope [95% CI]: all sizes; 3 largest sizes", title_fontsize=8.5)
        axes[0].set_ylabel("wall time per agent-step (µs)")
        fig.suptitle(title, fontsize=11.5)
    return fig


def _scaling_series(ax: Axes, label: str, n_states: np.ndarray, times: np.ndarray, fits: Mapping, n: int) -> None:
    agent, linestyle, marker = _SCALING_STYLE[label]
    color = agent_style(agent).color
    measured = np.isfinite(times).all(axis=1)
    S, us = n_states[measured], 1e6 * times[measured]
    ax.plot(np.repeat(S, us.shape[1]), us.ravel(), marker, color=color, alpha=0.35, markersize=4, linestyle="none")
    a, b = fits[f"{label}|{n}|all sizes"], fits[f"{label}|{n}|3 largest"]
    ax.plot(S, np.median(us, axis=1), color=color, linestyle=linestyle, marker=marker, markersize=5,
            label=f"{label}: {a[0]:.2f} [{a[1]:.2f}, {a[2]:.2f}]; top 3: {b[0]:.2f} [{b[1]:.2f}, {b[2]:.2f}]")
