"""The look of every figure: one palette, one style per agent, the rcParams, axis labels.

Each agent has one colour (Okabe & Ito's colour-blind-safe palette; Paul Tol's for the KL-UCB
variants), one display name,
one line style and one marker in every figure (`agent_style`): no two agents share both
line style and marker, so the curves stay apart in a grayscale print.  An agent this
module does not know (an extension such as ``bbn-toy``) gets a deterministic fallback.
All rcParams are set inside `style` (a context manager); nothing global changes.
`bbn.report.plots` re-exports these names.
"""

from __future__ import annotations

import contextlib
import textwrap
import zlib
from dataclasses import dataclass
from typing import Iterator

import matplotlib.style

__all__ = ["OKABE_ITO", "AgentStyle", "AGENT_STYLES", "agent_style", "style", "LABELS"]


#: Okabe & Ito (2008), "Color Universal Design": eight colours distinguishable with every
#: common colour-vision deficiency (no agent gets yellow: it vanishes on white).
OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky blue": "#56B4E9",
    "bluish green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish purple": "#CC79A7",
}


@dataclass(frozen=True)
class AgentStyle:
    """How one agent is drawn in every figure."""

    label: str
    """Display name (legend)."""
    color: str
    """Line and band colour (hex)."""
    linestyle: str | tuple
    """A matplotlib line style (a second cue for grayscale prints)."""
    marker: str = "o"
    """A matplotlib marker, drawn every tenth of the axes' diagonal (a third cue)."""
    mark_offset: float = 0.0
    """Where along the curve the markers start (a fraction of the axes' diagonal), so that
    the markers of different agents do not sit on one another."""


#: The style of every registered agent (`bbn.agents.REGISTRY`).
AGENT_STYLES: dict[str, AgentStyle] = {
    # the paper's four: four hues far apart (ζ-R-Max and ζ-EB must never read as two blues), four line
    # styles and four markers
    "bbn": AgentStyle("BBN", OKABE_ITO["vermillion"], "-", "o", 0.00),
    "zeta-rmax": AgentStyle("ζ-R-Max", OKABE_ITO["blue"], "--", "s", 0.025),
    "zeta-eb": AgentStyle("ζ-EB", OKABE_ITO["reddish purple"], "-.", "^", 0.05),
    "epsilon-greedy": AgentStyle("ε-greedy", OKABE_ITO["black"], ":", "D", 0.075),
    # the companions (drawn with BBN, not with the baselines above): other markers again
    "bbn-ns": AgentStyle("BBN-ns", OKABE_ITO["bluish green"], "--", "v", 0.0125),
    "rmax": AgentStyle("R-Max", OKABE_ITO["sky blue"], (0, (7, 1.5)), "P", 0.0375),
    "beb": AgentStyle("BEB", OKABE_ITO["orange"], (0, (6, 1.5, 1.5, 1.5, 1.5, 1.5)), "X", 0.0625),
    # the KL-UCB variants, drawn over their UCB originals: their own colour (Paul Tol's "bright"
    # scheme, colour-blind safe), marker and line style, so that overlapping curves stay apart
    "bbn-klucb": AgentStyle("BBN (KL-UCB)", "#AA3377", (0, (1, 1.5)), "*", 0.05),
    "bbn-ns-klucb": AgentStyle("BBN-ns (KL-UCB)", "#4477AA", (0, (5, 1.5, 1, 1.5, 1, 1.5)), "h", 0.0625),
}

#: Colours for agents not in `AGENT_STYLES` (Paul Tol's "muted" scheme, also
#: colour-blind safe and distinct from the Okabe-Ito colours above).
_FALLBACK_COLORS = ("#332288", "#117733", "#44AA99", "#88CCEE", "#999933", "#882255", "#AA4499", "#DDCC77")
_FALLBACK_LINESTYLES = ("-", "--", "-.", (0, (1, 1)), (0, (5, 2, 1, 2, 1, 2)))
_FALLBACK_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "h")

#: Axis labels, with their units.
LABELS = {
    "step": "time step",
    "cumulative_reward": "cumulative reward",
    "transition_error": "mean L1 transition error\n(per state-action pair)",
    "policy_value_error": r"policy value error $V^*(s_0) - V^{\pi}(s_0)$",
}

#: Colour of the change markers (neutral, never an agent colour).
CHANGE_COLOR = "#7F7F7F"

_STYLE_RC = {
    "font.family": "DejaVu Sans",  # ships with matplotlib: the same glyphs on every machine
    "font.size": 10,
    "axes.titlesize": 10.5,
    "axes.labelsize": 10,
    "legend.fontsize": 9.5,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.color": "#DDDDDD",
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.6,
    "legend.frameon": False,
    "figure.dpi": 100,
    "figure.facecolor": "white",
    "savefig.dpi": 150,
    "savefig.facecolor": "white",
    "pdf.fonttype": 42,  # embedded TrueType: selectable text
    "svg.hashsalt": "bbn",  # fixed ids should anyone save SVG
    "svg.fonttype": "path",
    "path.simplify": True,
}


@contextlib.contextmanager
def style(**rc: object) -> Iterator[None]:
    """Matplotlib's defaults plus the artifact's settings (and `rc`), only inside the block.

    A user's ``matplotlibrc`` does not leak in: figures look (and hash) the same everywhere.
    """
    with matplotlib.style.context(["default", {**_STYLE_RC, **rc}]):
        yield


def agent_style(agent: str) -> AgentStyle:
    """The style of `agent`; unknown names get a deterministic fallback (CRC-32 of the name).

    >>> agent_style("zeta-eb").label
    'ζ-EB'
    >>> agent_style("bbn-toy") == agent_style("bbn-toy"), agent_style("bbn-toy").label
    (True, 'BBN-toy')
    >>> agent_style("my-agent").label
    'my-agent'
    """
    if not isinstance(agent, str):
        raise TypeError(f"`agent` must be an agent name (str); got {type(agent).__name__}")
    if agent in AGENT_STYLES:
        return AGENT_STYLES[agent]
    h = zlib.crc32(agent.encode())
    base = max((k for k in AGENT_STYLES if agent.startswith(k + "-")), key=len, default=None)
    return AgentStyle(
        agent if base is None else AGENT_STYLES[base].label + agent[len(base) :],  # bbn-klucb -> BBN-klucb
        _FALLBACK_COLORS[h % len(_FALLBACK_COLORS)],
        _FALLBACK_LINESTYLES[(h // len(_FALLBACK_COLORS)) % len(_FALLBACK_LINESTYLES)],
        _FALLBACK_MARKERS[(h // 7) % len(_FALLBACK_MARKERS)],
        (h % 8) / 80,
    )


def wrap_text(text: str, width_inches: float, chars_per_inch: float = 11.5) -> str:
    """Break each line of `text` so that it fits a figure `width_inches` wide (10.5 pt type).

    >>> wrap_text("aaaa bbbb cccc", 1.0)
    'aaaa bbbb\\ncccc'
    """
    width = max(int(width_inches * chars_per_inch), 10)
    return "\n".join(textwrap.fill(line, width) for line in text.split("\n"))
