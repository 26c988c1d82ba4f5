"""Every figure of the artifact: the panels of the paper, byte-stable files.

Every agent is drawn in one style everywhere (`agent_style`, the palette and the rcParams
of `bbn.report.style`, re-exported here).

The panels draw on a given `~matplotlib.axes.Axes` from the arrays of an experiment
file (`bbn.engine.experiments.load`): ``reward_ext``, ``transition_error_l1`` shaped
(agent, run, step), ``policy_value_error`` shaped (agent, run, eval) with
``eval_steps``, and ``change_steps``.  A curve is the mean over runs with a 95%
Student-t confidence band of that mean (`mean_band`).  The figure builders
(`curves_figure`; `bbn.report.world_plots.world_figure`) return a `~matplotlib.figure.Figure` that is not
registered with pyplot (no backend, no ``plt.show``, nothing to close);
`save_figure` writes it as PNG and PDF without dates or version strings, so the
same data give byte-identical files.

>>> steps = np.arange(1, 4)
>>> with style():
...     fig = Figure()
...     ax = fig.add_subplot()
...     line = curve_band(ax, steps, np.array([[0.0, 1, 2], [2, 3, 4]]), "bbn")
>>> line.get_label(), line.get_color()
('BBN', '#D55E00')
"""

from __future__ import annotations

import io as _stdio
import os
from pathlib import Path
from typing import Any, Mapping, Sequence, cast

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.layout_engine import PlaceHolderLayoutEngine
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator
from scipy import stats

from .. import io
from .style import CHANGE_COLOR, LABELS, agent_style, style, wrap_text

__all__ = [
    "mean_band",
    "curve_band",
    "mark_changes",
    "cumulative_reward_panel",
    "transition_error_panel",
    "final_values_inset",
    "policy_value_error_panel",
    "PANELS",
    "curves_figure",
    "final_summary",
    "save_figure",
]

#: Metadata that would otherwise carry dates and version strings into the files.
_METADATA = {
    "png": {"Software": None},
    "pdf": {"Creator": None, "Producer": None, "CreationDate": None, "ModDate": None},
    "svg": {"Creator": None, "Date": None},
}


def mean_band(values: np.ndarray, level: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over runs and the two-sided Student-t confidence interval of that mean.

    Parameters
    ----------
    values : array_like, shape (runs, steps)
        One row per independent run.
    level : float, default 0.95
        Confidence level of the interval.

    Returns
    -------
    mean, low, high : numpy.ndarray, each shape (steps,)
        ``mean -+ t_{(1+level)/2, runs-1} * sd / sqrt(runs)`` with the sample
        standard deviation (``ddof=1``).  With a single run the band is the mean.

    Examples
    --------
    Two runs, so ``t = t_{0.975, 1} = 12.706`` and ``sd / sqrt(2) = |x1 - x2| / 2``:

    >>> mean, low, high = mean_band([[0.0, 0.0], [2.0, 4.0]])
    >>> mean, np.round(high - mean, 3)
    (array([1., 2.]), array([12.706, 25.412]))
    """
    v = np.asarray(values, dtype=float)
    if v.ndim != 2 or v.shape[0] < 1:
        raise ValueError(f"`values` must be a 2-D array (runs, steps) with at least one run; got shape {v.shape}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"`level` must be in (0, 1); got {level}")
    n = v.shape[0]
    mean = v.mean(axis=0)
    if n < 2:
        return mean, mean.copy(), mean.copy()
    half = stats.t.ppf(0.5 + level / 2.0, n - 1) * v.std(axis=0, ddof=1) / np.sqrt(n)
    return mean, mean - half, mean + half


def curve_band(
    ax: Axes, steps: np.ndarray, values: np.ndarray, agent: str, *, level: float = 0.95, band_alpha: float = 0.2
) -> Line2D:
    """Draw the mean of `values` (runs, steps) over runs against `steps`, with its band.

    Returns the mean's line (its label is the agent's display name).
    """
    steps = np.asarray(steps)
    mean, low, high = mean_band(values, level)
    if steps.shape != mean.shape:
        raise ValueError(f"`steps` has shape {steps.shape} but `values` has {mean.shape[0]} steps")
    st = agent_style(agent)
    (line,) = ax.plot(
        steps,
        mean,
        color=st.color,
        linestyle=st.linestyle,
        label=st.label,
        zorder=3,
        marker=st.marker,
        markevery=(st.mark_offset, 0.1),
        markersize=4.5,
        markeredgecolor="white",
        markeredgewidth=0.5,
    )
    dark = st.color.upper() in ("#000000", "#332288", "#882255")  # a dark band would hide the others
    ax.fill_between(steps, low, high, color=st.color, alpha=band_alpha * (0.6 if dark else 1.0), linewidth=0, zorder=2)
    return line


def mark_changes(
    ax: Axes, change_steps: Sequence[int] | np.ndarray, size: tuple[float, float] | None = None
) -> Line2D | None:
    """Mark every change of the world: a dashed vertical line at each step count in
    `change_steps` (the world changes after that many steps) and a triangle on top.

    Returns one proxy line labelled "world changes" for the legend (None without changes); with
    `size` (the mean L1 distance between the true models before and after a change, over all pairs
    and over the pairs it moved), a note in the panel's lower left says how much each change moves
    the world.
    """
    change_steps = [int(c) for c in np.asarray(change_steps, dtype=int).ravel()]
    if not change_steps:
        return None
    ax.grid(False, axis="x")  # vertical grid lines would read as more changes
    for c in change_steps:
        ax.axvline(c, color=CHANGE_COLOR, linestyle=(0, (4, 3)), linewidth=0.9, alpha=0.8, zorder=1)
    ax.plot(
        change_steps,
        [1.0] * len(change_steps),
        linestyle="none",
        marker="v",
        markersize=6,
        color=CHANGE_COLOR,
        transform=ax.get_xaxis_transform(),
        clip_on=False,
        zorder=4,
    )
    label = "world changes" if len(change_steps) > 1 else f"world change (after step {change_steps[0]})"
    if size is not None:
        ax.text(
            0.02,
            0.03,
            f"each change moves the true model by\nL1 {size[0]:.2f} per pair, {size[1]:.2f} per pair it moves",
            transform=ax.transAxes,
            fontsize=7,
            color=CHANGE_COLOR,
            va="bottom",
        )
    return Line2D(
        [], [], color=CHANGE_COLOR, linestyle=(0, (4, 3)), linewidth=0.9, marker="v", markersize=6, label=label
    )


def _agent_row(arrays: Mapping[str, np.ndarray], agent: str) -> int:
    names = [str(a) for a in arrays["agents"]]
    if agent not in names:
        raise ValueError(f"`agents`: {agent!r} is not in these data (they hold {', '.join(names)})")
    return names.index(agent)


def _steps(n: int) -> np.ndarray:
    return np.arange(1, n + 1)  # a value at index t is measured after t + 1 steps


def cumulative_reward_panel(
    ax: Axes, arrays: Mapping[str, np.ndarray], agents: Sequence[str], *, changes: bool = True
) -> list[Line2D]:
    """Fig. 1b / Fig. 2 left: running sum of the arrival rewards of each run."""
    lines = []
    for agent in agents:
        reward = np.asarray(arrays["reward_ext"][_agent_row(arrays, agent)])  # (runs, steps)
        lines.append(curve_band(ax, _steps(reward.shape[1]), np.cumsum(reward, axis=1), agent))
    ax.axhline(0.0, color="#BBBBBB", linewidth=0.8, zorder=1)
    return _finish(ax, arrays, lines, "cumulative_reward", changes)


def transition_error_panel(
    ax: Axes,
    arrays: Mapping[str, np.ndarray],
    agents: Sequence[str],
    *,
    changes: bool = True,
    final_inset: bool = True,
) -> list[Line2D]:
    """Fig. 1c / Fig. 2 right: mean over (s, a) of the L1 distance between true and learned P;
    with `final_inset`, the final values in an inset (`final_values_inset`)."""
    lines = []
    for agent in agents:
        err = np.asarray(arrays["transition_error_l1"][_agent_row(arrays, agent)])
        lines.append(curve_band(ax, _steps(err.shape[1]), err, agent))
    ax.set_ylim(bottom=0.0)
    if final_inset:
        final_values_inset(ax, arrays, agents)
    return _finish(ax, arrays, lines, "transition_error", changes)


def final_values_inset(
    ax: Axes,
    arrays: Mapping[str, np.ndarray],
    agents: Sequence[str],
    bounds: tuple[float, float, float, float] = (0.56, 0.45, 0.41, 0.40),
) -> Axes:
    """An inset of `ax` (at `bounds`, axes fractions; upper right, where the decayed L1 curves leave
    room) with each agent's L1 error after the last step: mean and 95% CI of the mean over runs
    (`mean_band`), on an axis zoomed to them.  Differences such as C2's (0.155 against 0.170) are
    invisible on the panel's 0-1.75 scale, and readable here."""
    inset = ax.inset_axes(bounds)
    n_steps = np.asarray(arrays["transition_error_l1"]).shape[-1]
    for k, agent in enumerate(agents):
        final = np.asarray(arrays["transition_error_l1"][_agent_row(arrays, agent)])[:, -1:]
        mean, low, high = (float(v[0]) for v in mean_band(final))
        st = agent_style(agent)
        inset.errorbar(
            [mean],
            [k],
            xerr=[[mean - low], [high - mean]],
            fmt=st.marker,
            color=st.color,
            ms=4,
            capsize=2.5,
            elinewidth=1.2,
            markeredgecolor="white",
            markeredgewidth=0.4,
        )
    inset.set_yticks(range(len(agents)), [agent_style(a).label for a in agents])
    inset.set_ylim(len(agents) - 0.5, -0.5)
    inset.tick_params(labelsize=7, length=2, pad=1.5)
    inset.xaxis.set_major_locator(MaxNLocator(3))
    inset.grid(axis="y", visible=False)
    inset.set_title(f"step {n_steps}: mean ± 95% CI", fontsize=7, loc="right", pad=2)
    inset.set_facecolor("white")
    inset.set_zorder(5)
    for side in ("top", "right"):
        inset.spines[side].set_visible(True)
    return inset


def policy_value_error_panel(
    ax: Axes, arrays: Mapping[str, np.ndarray], agents: Sequence[str], *, changes: bool = True
) -> list[Line2D]:
    """Lopes12's measure: ``V*(s0) - V^pi(s0)`` of the learned model's greedy policy, in the true MDP."""
    lines = []
    for agent in agents:
        pve = np.asarray(arrays["policy_value_error"][_agent_row(arrays, agent)])  # (runs, evals)
        lines.append(curve_band(ax, np.asarray(arrays["eval_steps"]), pve, agent))
    ax.set_ylim(bottom=0.0)
    return _finish(ax, arrays, lines, "policy_value_error", changes)


def _finish(ax: Axes, arrays: Mapping[str, np.ndarray], lines: list[Line2D], measure: str, changes: bool):
    ax.set_xlabel(LABELS["step"])
    ax.set_ylabel(LABELS[measure])
    ax.set_xlim(0, np.asarray(arrays["reward_ext"]).shape[-1])
    if changes:
        size = None
        if measure == "transition_error" and "change_l1_all" in arrays and np.size(arrays["change_l1_all"]):
            size = (float(np.mean(arrays["change_l1_all"])), float(np.mean(arrays["change_l1_changed"])))
        marker = mark_changes(ax, arrays.get("change_steps", ()), size)
        if marker is not None:
            lines.append(marker)
    return lines


#: The panel function of each measure name (the `measures` of `curves_figure`).
PANELS = {
    "cumulative_reward": cumulative_reward_panel,
    "transition_error": transition_error_panel,
    "policy_value_error": policy_value_error_panel,
}


def curves_figure(
    arrays: Mapping[str, np.ndarray],
    measures: Sequence[str],
    agents: Sequence[str] | Sequence[Sequence[str]],
    *,
    titles: Sequence[str | None] | None = None,
    suptitle: str | None = None,
    panel_size: tuple[float, float] = (4.0, 3.3),
    legend: str = "below",
) -> Figure:
    """One row of panels (one per name in `measures`, see `PANELS`) with one shared legend.

    Parameters
    ----------
    arrays : the arrays of one experiment file (`bbn.engine.experiments.load`).
    measures : panel names, left to right (a name may repeat, with other agents).
    agents : agent names for every panel, or one sequence of names per panel.
    titles : one title per panel (None: no titles).
    suptitle : a title above the row.
    panel_size : (width, height) in inches of one panel.
    legend : ``"below"`` (one row under the panels) or ``"right"`` (a column beside them).
    """
    measures, groups = _panel_groups(measures, agents, titles, legend)
    with style():
        w, h = panel_size
        n = len(measures)
        fig = Figure(
            figsize=(w * n + (1.6 if legend == "right" else 0.0), h + (0.55 if legend == "below" else 0.0)),
            layout="constrained",
        )
        # the constrained engine's `set` takes wspace (cast: the base class's does not)
        cast(Any, fig.get_layout_engine()).set(wspace=0.06)  # tick labels of neighbouring panels must not touch
        axes = fig.subplots(1, n, squeeze=False, sharey=len(set(measures)) == 1)[0]  # same measure: same scale
        handles: dict[str, Line2D] = {}
        markers: dict[str, Line2D] = {}  # the change marker goes last
        for i, (ax, measure, group) in enumerate(zip(axes, measures, groups)):
            for line in PANELS[measure](ax, arrays, group):
                (markers if cast(str, line.get_label()).startswith("world change") else handles).setdefault(
                    cast(str, line.get_label()), line
                )  # our labels are strs
            if titles is not None and titles[i]:
                ax.set_title(titles[i], loc="left", pad=10)  # room for the change markers
        handles.update(markers)
        if len(set(measures)) == 1:
            for ax in axes[1:]:
                ax.set_ylabel("")  # the shared axis is labelled once, on the left
        if suptitle:
            fig.suptitle(wrap_text(suptitle, fig.get_figwidth()), x=0.01, ha="left", fontsize=10.5)
        _shared_legend(fig, list(handles.values()), n, legend)
    return fig


def _panel_groups(
    measures: Sequence[str],
    agents: Sequence[str] | Sequence[Sequence[str]],
    titles: Sequence[str | None] | None,
    legend: str,
) -> tuple[list[str], list[list[str]]]:
    """`curves_figure`'s arguments checked: the measures and one list of agents per panel."""
    measures = list(measures)
    unknown = [m for m in measures if m not in PANELS]
    if not measures or unknown:
        raise ValueError(f"`measures` must be names among {', '.join(PANELS)}; got {measures}")
    groups = [list(agents)] * len(measures) if agents and isinstance(agents[0], str) else [list(g) for g in agents]
    if len(groups) != len(measures):
        raise ValueError(f"`agents` gives {len(groups)} agent lists for {len(measures)} panels")
    if titles is not None and len(titles) != len(measures):
        raise ValueError(f"`titles` must have one entry per panel ({len(measures)}); got {len(titles)}")
    if legend not in ("below", "right"):
        raise ValueError(f"`legend` must be 'below' or 'right'; got {legend!r}")
    return measures, cast(list[list[str]], groups)  # lists of names either way


def _shared_legend(fig: Figure, handles: list[Line2D], n_panels: int, legend: str) -> None:
    """One legend for the row: a row under `n_panels` panels (``"below"``) or a column beside them."""
    if legend == "below":
        k = len(handles)
        ncols = (k if k <= 5 else -(-k // 2)) if n_panels > 1 else min(k, 2)
        fig.legend(handles=handles, loc="outside lower center", ncols=ncols, handlelength=2.6, columnspacing=1.4)
    else:
        fig.legend(handles=handles, loc="outside right center", handlelength=2.6)


# --- numbers and files -----------------------------------------------------------------------


def final_summary(arrays: Mapping[str, np.ndarray], agents: Sequence[str], level: float = 0.95):
    """A table of each agent's values after the last step: mean over runs and the `level` t-interval.

    Columns: cumulative reward, transition error, policy value error, each as
    ``mean``, ``low``, ``high``.  Returns a `pandas.DataFrame` indexed by display name.
    """
    rows = {}
    for agent in agents:
        k = _agent_row(arrays, agent)
        last = {
            "cumulative reward": np.asarray(arrays["reward_ext"][k]).sum(axis=1),
            "transition error": np.asarray(arrays["transition_error_l1"][k])[:, -1],
            "policy value error": np.asarray(arrays["policy_value_error"][k])[:, -1],
        }
        row = {}
        for measure, values in last.items():
            mean, low, high = mean_band(values[:, None], level)
            row.update({(measure, "mean"): mean[0], (measure, "low"): low[0], (measure, "high"): high[0]})
        rows[agent_style(agent).label] = row
    table = pd.DataFrame.from_dict(rows, orient="index")
    table.columns = pd.MultiIndex.from_tuples(table.columns)
    return table


def _write_if_changed(path: Path, data: bytes) -> None:
    """Write `data` atomically (`bbn.io.atomic_write_bytes`); leave an identical file alone."""
    if path.is_file() and path.read_bytes() == data:
        return
    io.atomic_write_bytes(path, data)


def save_figure(
    fig: Figure, figures_dir: str | Path, stem: str, *, formats: Sequence[str] = ("png", "pdf"), dpi: int = 150
) -> dict[str, Path]:
    """Write `fig` as ``<figures_dir>/<stem>.<format>`` for each format; byte-identical on re-runs.

    Dates, creator and producer strings are left out of the files, so the same figure
    gives the same bytes whenever and wherever it is saved (with the pinned versions);
    a file that already holds those bytes is not rewritten.  The figure's layout is
    computed once and then frozen (its layout engine becomes ``"none"``), so every
    format and every later save use the same positions.

    Returns
    -------
    dict
        Format -> path written, e.g. ``{"png": .../fig1b.png, "pdf": .../fig1b.pdf}``.
    """
    if not stem or "/" in stem or os.sep in stem:
        raise ValueError(f"`stem` must be a file name without directory or suffix; got {stem!r}")
    unknown = [f for f in formats if f not in _METADATA]
    if unknown:
        raise ValueError(f"`formats` must be among {', '.join(_METADATA)}; got {unknown}")
    figures_dir = Path(figures_dir)
    paths = {}
    with style():
        # Lay the figure out once, then freeze it: a layout engine re-run on every save starts from the
        # previous positions (last-bit differences) and measures text per renderer (PNG vs PDF).
        if fig.get_layout_engine() is not None and not isinstance(fig.get_layout_engine(), PlaceHolderLayoutEngine):
            fig.draw_without_rendering()
            fig.set_layout_engine("none")
        for fmt in formats:
            buf = _stdio.BytesIO()
            fig.savefig(buf, format=fmt, dpi=dpi, metadata=_METADATA[fmt])
            paths[fmt] = figures_dir / f"{stem}.{fmt}"
            _write_if_changed(paths[fmt], buf.getvalue())
    return paths
