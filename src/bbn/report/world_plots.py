"""The figure of the grid world (the paper's figure 1): cells by noise, the cells that change,
the optimal greedy path and V*.  Drawn in the palette and style of `bbn.report.plots`."""

from __future__ import annotations

from typing import Sequence, cast

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from ..world.gridworld import MOVES, intended_cell
from .style import style, wrap_text

__all__ = ["world_panel", "world_figure"]


# --- the world -------------------------------------------------------------------------------

_CELL_COLORS = {"low": "#FFFFFF", "noisy": "#000000", "gray": "#A6A6A6"}
_RED_DOT = "#E8000B"


def _greedy_path(policy: np.ndarray, start: int, shape: tuple[int, int], goal: Sequence[int]) -> list[int]:
    """Cells visited from `start` when every action has its intended outcome (stops at a goal or a loop)."""
    path, s = [start], start
    while s not in goal:
        nxt = intended_cell(s, int(policy[s]), shape)
        if nxt in path:
            break
        path.append(nxt)
        s = nxt
    return path


def world_panel(
    ax: Axes,
    mdp,
    policy: np.ndarray | None = None,
    V: np.ndarray | None = None,
    *,
    cmap: str = "cividis",
    numbers: bool = True,
):
    """Draw a grid world (Fig. 1a).

    Without `V`: the cell types as in the paper (white low-noise cells, black noisy
    cells, gray penalty cells), start I, goal G, a red dot on every cell the change
    schedules touch.  With `V` (S,): a heatmap of `V` with its value in each cell
    (the cell types are then shown by the other panel).  With `policy` (S,): an arrow
    per cell for its action (a ring for *stay*); the path the policy takes from the
    start when every move succeeds is drawn bold.

    Parameters
    ----------
    ax : the axes to draw on.
    mdp : a `bbn.world.mdp.TabularMDP` with a ``layout``.
    policy : (S,) integer actions in `bbn.world.gridworld.ACTIONS` order, or None.
    V : (S,) state values, or None.
    numbers : write the cell index in each cell's corner.

    Returns
    -------
    The heatmap's image (for a colour bar) when `V` is given, else None.
    """
    layout = getattr(mdp, "layout", None)
    if layout is None:
        raise ValueError("`mdp` has no grid layout to draw (mdp.layout is None)")
    rows, cols = layout.shape
    S = rows * cols
    if policy is not None and np.shape(policy) != (S,):
        raise ValueError(f"`policy` must have shape ({S},); got {np.shape(policy)}")
    if V is not None and np.shape(V) != (S,):
        raise ValueError(f"`V` must have shape ({S},); got {np.shape(V)}")
    V = None if V is None else np.asarray(V, dtype=float)
    image, dark = _backgrounds(ax, layout, V, cmap)
    ink = np.where(dark, "white", "black")
    for k in range(rows + 1):  # cell borders
        ax.plot([-0.5, cols - 0.5], [k - 0.5, k - 0.5], color="#555555", linewidth=0.8, zorder=1)
    for k in range(cols + 1):
        ax.plot([k - 0.5, k - 0.5], [-0.5, rows - 0.5], color="#555555", linewidth=0.8, zorder=1)
    _cell_marks(ax, mdp, V, ink, numbers)
    if policy is not None:
        _policy_arrows(ax, mdp, np.asarray(policy), ink, half=0.3 if V is None else 0.2)  # shorter beside values
    ax.set_xlim(-0.5, cols - 0.5)
    ax.set_ylim(rows - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)
    for spine in ax.spines.values():
        spine.set_visible(False)
    return image


def _backgrounds(ax: Axes, layout, V: np.ndarray | None, cmap: str):
    """The cells' fill: their types (no `V`) or a heatmap of `V`; (image or None, which cells are dark)."""
    rows, cols = layout.shape
    S = rows * cols
    if V is not None:
        image = ax.imshow(V.reshape(rows, cols), cmap=cmap, origin="upper", interpolation="nearest", zorder=0)
        rgba = cast(np.ndarray, image.cmap(image.norm(V)))  # an array in, an (S, 4) array out
        return image, (0.299 * rgba[:, 0] + 0.587 * rgba[:, 1] + 0.114 * rgba[:, 2]) < 0.5
    gray, noisy = set(layout.gray), set(layout.noisy)
    dark = np.zeros(S, dtype=bool)  # cells drawn dark: their marks are white
    for s in range(S):
        kind = "gray" if s in gray else "noisy" if s in noisy else "low"
        r, c = divmod(s, cols)
        ax.add_patch(Rectangle((c - 0.5, r - 0.5), 1, 1, facecolor=_CELL_COLORS[kind], edgecolor="none"))
        dark[s] = kind == "noisy"
    return None, dark


def _cell_marks(ax: Axes, mdp, V: np.ndarray | None, ink: np.ndarray, numbers: bool) -> None:
    """Per cell: I or G, the cell index (`numbers`), and its value (with `V`) or a red dot (a changing cell)."""
    layout = mdp.layout
    cols = layout.shape[1]
    goal, red = set(layout.goal), set(layout.red)
    for s in range(layout.shape[0] * cols):
        r, c = divmod(s, cols)
        if s == mdp.start or s in goal:
            ax.text(
                c - 0.42,
                r - 0.40,
                "I" if s == mdp.start else "G",
                ha="left",
                va="top",
                fontsize=11,
                fontweight="bold",
                color=ink[s],
                zorder=5,
            )
        if numbers:
            ax.text(
                c + 0.44, r + 0.44, str(s), ha="right", va="bottom", fontsize=6.5, color=ink[s], alpha=0.7, zorder=5
            )
        if V is not None:
            ax.text(c - 0.44, r + 0.44, f"{V[s]:.2f}", ha="left", va="bottom", fontsize=7, color=ink[s], zorder=5)
        elif s in red:
            ax.plot(
                c + 0.32,
                r - 0.32,
                marker="o",
                markersize=6.5,
                color=_RED_DOT,
                markeredgecolor="white",
                markeredgewidth=0.6,
                zorder=5,
            )


def _policy_arrows(ax: Axes, mdp, policy: np.ndarray, ink: np.ndarray, half: float) -> None:
    """An arrow per cell for its action (a ring for *stay*), bold on the path from the start."""
    layout = mdp.layout
    cols = layout.shape[1]
    on_path = set(_greedy_path(policy, mdp.start, layout.shape, sorted(set(layout.goal)))[:-1])
    for s in range(layout.shape[0] * cols):
        r, c = divmod(s, cols)
        dr, dc = MOVES[int(policy[s])]
        bold = s in on_path
        if (dr, dc) == (0, 0):
            ax.plot(
                c,
                r,
                marker="o",
                markersize=7 if bold else 5,
                markerfacecolor="none",
                markeredgecolor=ink[s],
                markeredgewidth=2.0 if bold else 1.2,
                zorder=4,
            )
            continue
        ax.annotate(
            "",
            xy=(c + half * dc, r + half * dr),
            xytext=(c - half * dc, r - half * dr),
            arrowprops=dict(
                arrowstyle="-|>",
                color=ink[s],
                linewidth=2.4 if bold else 1.1,
                mutation_scale=14 if bold else 9,
                shrinkA=0,
                shrinkB=0,
            ),
            zorder=4,
        )


def world_figure(
    mdp,
    policy: np.ndarray,
    V: np.ndarray,
    *,
    gamma: float = 0.95,
    penalty: float | None = None,
    alpha_low: float = 0.1,
    alpha_noisy: float = 1.0,
    title: str | None = None,
) -> Figure:
    """Fig. 1a: the cell types with the optimal policy (left) and ``V*`` with the policy (right).

    Parameters
    ----------
    mdp : a `bbn.world.mdp.TabularMDP` with a layout.
    policy, V : (S,) optimal policy and its values (`bbn.world.mdp.policy_iteration`).
    gamma : the discount of `V` (for the colour-bar label).
    penalty : reward of the gray cells (legend; default: read from ``mdp.R``).
    alpha_low, alpha_noisy : the Dirichlet concentrations of the world (legend; defaults: `GridConfig`'s).
    title : a title above the panels (e.g. which world this is and how common its optimal path is).
    """
    layout = mdp.layout
    if penalty is None:
        penalty = float(mdp.R[layout.gray[0]]) if layout.gray else 0.0
    with style():
        fig = Figure(figsize=(8.0, 4.55 if title else 4.3), layout="constrained")
        left, right = fig.subplots(1, 2)
        world_panel(left, mdp, policy)
        image = world_panel(right, mdp, policy, V)
        left.set_title("cells and optimal policy", loc="left")
        right.set_title(f"optimal values $V^*(s)$, γ = {gamma:g}", loc="left")
        fig.colorbar(image, ax=right, shrink=0.85, label=r"$V^*(s)$ (discounted reward)")
        handles = [
            Patch(facecolor=_CELL_COLORS["low"], edgecolor="#555555", label=f"low noise (α = {alpha_low:g})"),
            Patch(facecolor=_CELL_COLORS["noisy"], edgecolor="#555555", label=f"noisy (α = {alpha_noisy:g})"),
            Patch(
                facecolor=_CELL_COLORS["gray"],
                edgecolor="#555555",
                label=f"penalty ({penalty:g} on arrival)".replace("-", "\u2212"),
            ),  # a true minus sign
            Line2D(
                [],
                [],
                linestyle="none",
                marker="o",
                markersize=6.5,
                color=_RED_DOT,
                label="cells that change (assumed: lost red dots)",
            ),
            Line2D(
                [],
                [],
                linestyle="none",
                marker=r"$\rightarrow$",
                markersize=11,
                color="black",
                label="optimal action (bold: path from I)",
            ),
        ]
        if np.any(np.asarray(policy) == MOVES.index((0, 0))):
            handles.append(
                Line2D(
                    [],
                    [],
                    linestyle="none",
                    marker="o",
                    markerfacecolor="none",
                    markeredgecolor="black",
                    markersize=6,
                    label="optimal action: stay",
                )
            )
        fig.legend(handles=handles, loc="outside lower center", ncols=2, handlelength=1.6, columnspacing=1.2)
        if title:
            fig.suptitle(wrap_text(title, fig.get_figwidth()), x=0.01, ha="left", fontsize=10.5)
    return fig
