"""Figures of the non-stationary settings beyond the curves of Fig. 2: the Kaplan-Meier curves of the
recovery after the single change, the spread of the individual runs (claim C7), and BBN's UCB bonus
against its Q gaps at every C.  Each returns a `matplotlib.figure.Figure` (not in pyplot; save with
`bbn.report.plots.save_figure`)."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from ..analysis import curves
from ..analysis.claims import metric_values
from ..analysis.metrics import RECOVERY_BASELINE, RECOVERY_MARGIN
from .plots import agent_style, style

__all__ = ["recovery_figure", "spread_figure", "exploration_figure"]


def _row(arrays: Mapping[str, np.ndarray], agent: str) -> int:
    names = [str(a) for a in arrays["agents"]]
    if agent not in names:
        raise ValueError(f"`agents`: {agent!r} is not in these data (they hold {', '.join(names)})")
    return names.index(agent)


def recovery_figure(
    arrays: Mapping[str, np.ndarray], agents: Sequence[str], threshold: float | None, title: str = ""
) -> Figure:
    """Kaplan-Meier curves of the time to recover after the (first) change: the share of runs not yet
    back to their own pre-change L1 level (left) and, with `threshold`, to the common threshold (right).
    A run that never recovers is censored at the end (a tick on its curve's last step)."""
    change = int(np.asarray(arrays["change_steps"])[0])
    panels: list[tuple[str, float | None]] = [("to its own pre-change level (x 1.05)", None)]
    if threshold is not None:
        panels.append((f"to the common level {threshold:.3f}", float(threshold)))
    with style():
        fig = Figure(figsize=(4.1 * len(panels), 3.8), layout="constrained")
        axes = np.atleast_1d(fig.subplots(1, len(panels), sharey=True))
        for ax, (label, theta) in zip(axes, panels):
            for agent in agents:
                l1 = arrays["transition_error_l1"][_row(arrays, agent)]
                res = curves.time_to_recover(l1, change, RECOVERY_MARGIN, RECOVERY_BASELINE, theta)
                t, s = curves.kaplan_meier(res.steps, res.recovered)
                st = agent_style(agent)
                x, y = np.append(t, res.horizon), np.append(s, s[-1])
                ax.step(x, y, where="post", color=st.color, linestyle=st.linestyle, label=st.label)
                censored = int((~res.recovered).sum())
                if censored:
                    ax.plot([res.horizon], [s[-1]], marker="|", markersize=9, color=st.color)
            ax.set_title(f"recovery {label}", loc="left", fontsize=9)
            ax.set_xlabel(f"steps after the change (horizon {res.horizon})")
            ax.set_ylim(-0.02, 1.02)
        axes[0].set_ylabel("share of runs not yet recovered")
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=8)
        if title:
            fig.suptitle(title, x=0.01, ha="left", fontsize=10)
    return fig


def spread_figure(arrays: Mapping[str, np.ndarray], agents: Sequence[str], title: str = "") -> Figure:
    """Every run's final cumulative reward (left) and final L1 error (right), one column of dots per
    agent with its median and interquartile range: the variances that claim C7 compares."""
    metrics = (("cum_reward_final", "final cumulative reward"), ("l1_final", "final L1 transition error"))
    with style():
        fig = Figure(figsize=(8.2, 3.6), layout="constrained")
        axes = fig.subplots(1, 2)
        for ax, (metric, label) in zip(axes, metrics):
            values = metric_values(arrays, metric)
            for k, agent in enumerate(agents):
                x = np.asarray(values[agent])
                st = agent_style(agent)
                jitter = np.linspace(-0.18, 0.18, x.size)
                ax.plot(k + jitter, x, linestyle="none", marker=st.marker, markersize=4, color=st.color, alpha=0.8)
                q1, med, q3 = np.percentile(x, [25, 50, 75])
                ax.plot([k - 0.3, k + 0.3], [med, med], color="black", linewidth=1.4)
                ax.plot([k, k], [q1, q3], color="black", linewidth=3, alpha=0.35, solid_capstyle="butt")
            ax.set_xticks(range(len(agents)), [agent_style(a).label for a in agents], rotation=20)
            ax.set_ylabel(label)
            ax.set_title(label, loc="left", fontsize=9)
        fig.suptitle(
            (f"{title} · " if title else "") + "one dot per run; bar: median, shade: quartiles",
            x=0.01,
            ha="left",
            fontsize=10,
        )
    return fig


def exploration_figure(table: Mapping[str, Any], paper_C: float = 5.0) -> Figure:
    """BBN at the end of its runs, against C: the median UCB bonus of the greedy arm and the median gap
    between the best and the second-best Q on the figure's optimal path (left); the share of the path's
    cells where the UCB arm is not greedy and the share of the last steps spent on penalty cells (middle);
    the final cumulative reward (right)."""
    C = np.asarray(table["C"], dtype=float)
    with style():
        fig = Figure(figsize=(10.0, 3.3), layout="constrained")
        a, b, c = fig.subplots(1, 3)
        a.plot(C, table["bonus_median"], marker="o", label="UCB bonus of the greedy arm (median)")
        a.plot(C, table["gap_median"], marker="s", label="Q gap: best - second best (median)")
        a.set_yscale("log")
        a.set_ylabel("value")
        b.plot(C, table["non_greedy_share"], marker="o", label="path cells where UCB is not greedy")
        b.plot(C, table["penalty_rate_last"], marker="s", label=f"steps on penalty cells (last {table['last']})")
        b.set_ylim(0, 1)
        b.set_ylabel("share")
        c.plot(C, table["reward_final_mean"], marker="o", color="black")
        c.axhline(0, color="#888888", linewidth=0.8)
        c.set_ylabel("final cumulative reward (mean)")
        for ax in (a, b, c):
            ax.set_xscale("log", base=2)
            ax.set_xticks(C, [f"{x:g}" for x in C])
            ax.minorticks_off()
            ax.set_xlabel("C (UCB weight of eq. 5)")
            ax.axvline(paper_C, color="#888888", linestyle=":", linewidth=1)
        a.legend(fontsize=7, loc="upper left")
        b.legend(fontsize=7, loc="upper left")
        fig.suptitle(
            f"BBN after {table['n_steps']} steps (stationary, {table['n_runs']} runs), on the figure's optimal "
            "path; dotted line: the paper's C",
            x=0.01,
            ha="left",
            fontsize=10,
        )
    return fig
