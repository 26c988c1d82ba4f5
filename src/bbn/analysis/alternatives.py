"""The interpretation alternatives of `bbn.analysis.sensitivity`, as plain data.

An `Alternative` is a change of the experiment config (`ExperimentConfig` fields) and/or
agent overrides, and the experiments it affects; `ALTERNATIVES` lists those the
sensitivity table decides the claims under (see paper/interpretation.md for each axis),
`DEFAULT` the choices of the default data; `C8_YARDSTICKS` the alternatives of C8's rule, which
re-run nothing (C8 is decided from the sweeps).  Nothing here runs: `bbn.analysis.sensitivity`
runs and decides them (and re-exports these names).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Sequence

from ..agents import convention_overrides
from ..engine.config import EXPERIMENTS, ExperimentConfig
from ..world.gridworld import MOVES, intended_cell

__all__ = [
    "AGENTS",
    "GRID_SHAPE",
    "check_interior",
    "Alternative",
    "RE23_WORLD_FILES",
    "DEFAULT",
    "ALTERNATIVES",
    "RE23_BASELINES",
    "PENDING_ALTERNATIVES",
    "C8_YARDSTICKS",
]


#: The agents the claims use (the paper's baselines and both BBN variants).
AGENTS = ("bbn", "bbn-ns", "zeta-rmax", "zeta-eb", "epsilon-greedy")
#: The grid the red cells live on (`bbn.world.gridworld.GridConfig` default).
GRID_SHAPE = (5, 5)
_NON_STATIONARY = ("single-change", "periodic-change")


def check_interior(cells: Sequence[int], shape: tuple[int, int] = GRID_SHAPE) -> tuple[int, ...]:
    """`cells` if every one is an interior cell (all five moves lead to distinct cells), else ValueError.

    >>> check_interior((6, 7, 8, 12))
    (6, 7, 8, 12)
    """
    cells = tuple(int(c) for c in cells)
    for c in cells:
        if len({intended_cell(c, a, shape) for a in range(len(MOVES))}) != len(MOVES):
            raise ValueError(f"`red` cell {c} is not an interior cell of the {shape[0]}x{shape[1]} grid")
    if len(set(cells)) < 2:
        raise ValueError("`red` must hold at least two distinct cells")
    return cells


@dataclass(frozen=True)
class Alternative:
    """One interpretation alternative: what changes, and which experiments it touches."""

    label: str
    """Short name; also the folder ``data_dir/sensitivity/<label>``."""
    axis: str
    """The interpretation question (see paper/interpretation.md)."""
    description: str
    experiments: tuple[str, ...]
    """Experiments whose data change (the others are the default data)."""
    config: tuple[tuple[str, Any], ...] = ()
    """`ExperimentConfig` field replacements."""
    overrides: tuple[tuple[str, str, Any], ...] = ()
    """(agent, parameter, value) agent overrides."""

    def __post_init__(self) -> None:
        names = {f.name for f in fields(ExperimentConfig)}
        for key, value in self.config:
            if key not in names or key in ("name", "agents", "overrides"):
                raise ValueError(f"`config`: {key!r} is not a replaceable ExperimentConfig field")
            if key == "red":
                check_interior(value)
        for agent, _, _ in self.overrides:
            if agent not in AGENTS:
                raise ValueError(f"`overrides`: agent {agent!r} is not among {', '.join(AGENTS)}")
        bad = [e for e in self.experiments if e not in EXPERIMENTS]
        if bad:
            raise ValueError(f"`experiments`: unknown experiment {bad[0]!r}")

    @property
    def agents_changed(self) -> tuple[str, ...] | None:
        """Agents whose numbers change (None: every agent, i.e. the world or the schedule changes).  A
        convention profile changes only the agents it sets a field of."""
        fields_ = dict(self.config)
        if set(fields_) - {"conventions"}:
            return None
        profile = tuple(
            a for a in AGENTS if "conventions" in fields_ and convention_overrides(fields_["conventions"], a)
        )
        return tuple(dict.fromkeys((*profile, *(a for a, _, _ in self.overrides))))


#: Re23's ten worlds with the -1 penalty (repository-relative; see data/external/re23/README.md).
RE23_WORLD_FILES = tuple(f"data/external/re23/Stationary_-1_{i}.npz" for i in range(1, 11))

DEFAULT = Alternative(
    "default",
    "-",
    "one world shared by the 20 runs; bbn backup 'sync'; eq. 6 'as-written'; zeta-R-Max m = 0.9; "
    "red cells = the gray cells 6, 7, 8, 12; single change 'derange-actions'; swaps move whole "
    "distributions (`change_frame='absolute'`); the L1 error over all pairs",
    (),
)

ALTERNATIVES: tuple[Alternative, ...] = (
    Alternative(
        "world-per-run",
        "W5 one world or one per run",
        "each run on its own generated world (`world_per_run=True`)",
        EXPERIMENTS,
        config=(("world_per_run", True),),
    ),
    Alternative(
        "bbn-converge",
        "B3 BBN backup",
        "bbn: Bellman backup iterated to convergence each step (`backup='converge'`)",
        EXPERIMENTS,
        overrides=(("bbn", "backup", "converge"),),
    ),
    Alternative(
        "bbn-visited",
        "B3 BBN backup",
        "bbn: only the visited pair is backed up (`backup='visited'`)",
        EXPERIMENTS,
        overrides=(("bbn", "backup", "visited"),),
    ),
    Alternative(
        "eq6-discounted-ucb",
        "S1 reading of eq. 6",
        "bbn-ns: discounted UCB of Garivier & Moulines lifted to the network (`reading='discounted-ucb'`)",
        _NON_STATIONARY,
        overrides=(("bbn-ns", "reading", "discounted-ucb"),),
    ),
    Alternative(
        "eq6-recursive",
        "S1 reading of eq. 6",
        "bbn-ns: Q_{t-dt} is Q_ns itself, no Bellman term (`reading='recursive'`)",
        _NON_STATIONARY,
        overrides=(("bbn-ns", "reading", "recursive"),),
    ),
    Alternative(
        "zeta-rmax-m2",
        "Z4 m of zeta-R-Max",
        "zeta-R-Max with m = 2 (Re23's fitted value) instead of 0.9",
        EXPERIMENTS,
        overrides=(("zeta-rmax", "m", 2.0),),
    ),
    Alternative(
        "red-7-11-13-17",
        "N1 the red cells",
        "red cells 7, 11, 13, 17: the two noisy interior cells (11, 13) and the interior cells above and "
        "below the centre (7, 17); all interior, so swaps in the frame of relative moves are defined too",
        _NON_STATIONARY,
        config=(("red", (7, 11, 13, 17)),),
    ),
    Alternative(
        "swap-states",
        "N2 the single change",
        "at t = 900 the red cells' transition distributions are permuted, whole, among the cells "
        "(`change_mode='swap-states'`; co-primary with the derangement in the headline)",
        ("single-change",),
        config=(("change_mode", "swap-states"),),
    ),
    Alternative(
        "swap-states-relative",
        "N2 the single change",
        "as `swap-states`, in the frame of relative moves (the probability of each move travels, so "
        "transitions stay local; `change_mode='swap-states'`, `change_frame='relative'`)",
        ("single-change",),
        config=(("change_mode", "swap-states"), ("change_frame", "relative")),
    ),
    Alternative(
        "periodic-relative",
        "N3 the periodic change",
        "every 200 steps two red cells swap their distributions in the frame of relative moves "
        "(`change_frame='relative'`; the default of this artifact's first version)",
        ("periodic-change",),
        config=(("change_frame", "relative"),),
    ),
    Alternative(
        "l1-visited-pairs",
        "M3 unvisited pairs in the L1 error",
        "the average L1 transition error over the pairs the run has tried, not over all 125 "
        "(`l1_pairs='visited'`; the trajectories are those of the default)",
        EXPERIMENTS,
        config=(("l1_pairs", "visited"),),
    ),
    Alternative(
        "re23-worlds",
        "W9 our worlds or Re23's",
        "the ten worlds of Re23 (the ReScience replication of Lopes12) with the -1 penalty, "
        "`data/external/re23/Stationary_-1_{1..10}.npz`: run i on world (i mod 10) + 1 (`world_files`)",
        EXPERIMENTS,
        config=(("world_files", RE23_WORLD_FILES),),
    ),
    Alternative(
        "cr-sums",
        "B1 cumulative rewards",
        "bbn and bbn-ns: cr_i and cr_e are both sums over the pair's visits, not means "
        "(`internal='sum'`, `external='sum'`)",
        EXPERIMENTS,
        overrides=tuple((a, p, "sum") for a in ("bbn", "bbn-ns") for p in ("internal", "external")),
    ),
    Alternative(
        "exact-ties",
        "B6 ties",
        "every agent breaks ties only between exactly equal values (`tie_tol=0`), so rounding in the "
        "last bits decides near-ties: its numbers hold for this machine's arithmetic only (its BLAS "
        "kernel, the order of the planners' compiled operations) and change with either",
        EXPERIMENTS,
        overrides=tuple((a, "tie_tol", 0.0) for a in AGENTS),
    ),
)

#: Every baseline under Re23's conventions (the profile ``ExperimentConfig.conventions = "re23"``).
RE23_BASELINES: dict[str, Any] = dict(
    label="re23-baselines",
    axis="Z the baselines' conventions",
    description="zeta-R-Max, zeta-EB and epsilon-greedy under the convention profile of Re23's code "
    "(`conventions='re23'`, see paper/interpretation.md)",
    experiments=EXPERIMENTS,
    config=(("conventions", "re23"),),
)
#: Alternatives that this version of the engine cannot run yet: label -> what is missing.
PENDING_ALTERNATIVES: dict[str, str] = {}
if "conventions" in {f.name for f in fields(ExperimentConfig)}:
    ALTERNATIVES += (Alternative(**RE23_BASELINES),)
else:  # pending: needs the convention profiles (`ExperimentConfig.conventions`)
    PENDING_ALTERNATIVES[RE23_BASELINES["label"]] = "needs the field `ExperimentConfig.conventions` ('re23')"

#: The readings of C8's rule (`bbn.analysis.robustness.ROBUSTNESS_RULE`; decided by
#: `bbn.analysis.sensitivity.decide_c8`): label -> (description, its reading, the agents added to the
#: four swept ones in the between-agent gap, with their means in the experiments).  The first decides C8.
C8_YARDSTICKS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "default": ("comparative: BBN's local spread against zeta-R-Max's and zeta-EB's", "comparative", ()),
    "c8-absolute": (
        "absolute: BBN's local ratio below 1, the gap spanning the four swept agents (the first version's rule)",
        "absolute",
        (),
    ),
    "c8-with-epsilon-greedy": (
        "absolute, the gap spanning those four and epsilon-greedy, the baseline of every other claim (its "
        "mean in the experiments, which share the sweeps' seed and world)",
        "absolute",
        ("epsilon-greedy",),
    ),
}
