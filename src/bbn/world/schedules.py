"""Change schedules: when and how the true transition model changes during a run.

A schedule is plain data.  `change_steps(n_steps)` lists the step indices *before*
which the world changes (a change "at t = 900" takes effect for the 901st step,
index 900); `apply(P, step, rng, layout)` modifies one run's ``P`` in place.  The
randomness of a change comes from the run's own change stream (see `bbn.seeding`),
so every agent of a given run index faces the same changes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from .gridworld import from_relative, to_relative
from .mdp import GridLayout

__all__ = ["Stationary", "SingleChange", "PeriodicChange", "Schedule", "random_derangement"]


def random_derangement(n: int, rng: np.random.Generator) -> np.ndarray:
    """A uniformly random permutation of ``range(n)`` with no fixed point (rejection sampling).

    >>> sigma = random_derangement(5, np.random.default_rng(0))
    >>> bool(np.all(sigma != np.arange(5))), sorted(sigma.tolist())
    (True, [0, 1, 2, 3, 4])
    """
    if n < 2:
        raise ValueError(f"`n` must be at least 2 for a derangement; got {n}")
    while True:
        sigma = rng.permutation(n)
        if np.all(sigma != np.arange(n)):
            return sigma


def _cells(cells: tuple[int, ...] | None, layout: GridLayout | None) -> tuple[int, ...]:
    if cells is not None:
        return tuple(cells)
    if layout is None:
        raise ValueError("`cells`: the world has no layout, so the red cells must be given")
    return tuple(layout.red)


def _check_frame(frame: str) -> None:
    if frame not in ("absolute", "relative"):
        raise ValueError(f"`frame` must be 'absolute' or 'relative'; got {frame!r}")


def _swap_states(P: np.ndarray, s1: int, s2: int, layout: GridLayout | None, frame: str) -> None:
    if frame == "absolute":
        P[[s1, s2]] = P[[s2, s1]]
        return
    if layout is None:
        raise ValueError("`frame`='relative' needs a grid layout; use frame='absolute' for this world")
    S = P.shape[0]
    rel1 = to_relative(P[s1], s1, layout.shape)
    rel2 = to_relative(P[s2], s2, layout.shape)
    P[s1] = from_relative(rel2, s1, layout.shape, S)
    P[s2] = from_relative(rel1, s2, layout.shape, S)


@dataclass(frozen=True)
class Stationary:
    """The world never changes (setting i)."""

    name: str = "stationary"

    def change_steps(self, n_steps: int) -> list[int]:
        return []

    def apply(self, P: np.ndarray, step: int, rng: np.random.Generator, layout: GridLayout | None) -> None:
        raise AssertionError("a stationary schedule has no change to apply")


@dataclass(frozen=True)
class SingleChange:
    """One change at `step` (setting ii: t = 900).

    ``mode="derange-actions"`` (default): in each red cell, the per-action
    distributions are permuted by a random derangement (every action takes another
    action's distribution; Lopes12 / its replication).  ``mode="swap-states"``: the
    red cells' distributions are permuted among the cells by a random derangement of
    the cells (the paper's "swapping the transition distributions associated to the
    gray states"): whole (``frame="absolute"``, default: each ``P[s, a, :]`` moves
    unchanged to another cell), or in the frame of relative moves (``frame="relative"``:
    the probability of each move travels, so transitions stay local).
    """

    step: int
    """The step before which the world changes (the experiment's `change_step`: no default here,
    the experiment config holds it)."""
    mode: Literal["derange-actions", "swap-states"] = "derange-actions"
    cells: tuple[int, ...] | None = None
    frame: Literal["absolute", "relative"] = "absolute"
    name: str = "single-change"

    def __post_init__(self) -> None:
        if self.step < 1:
            raise ValueError(f"`step` must be a positive integer; got {self.step}")
        if self.mode not in ("derange-actions", "swap-states"):
            raise ValueError(f"`mode` must be 'derange-actions' or 'swap-states'; got {self.mode!r}")
        _check_frame(self.frame)

    def change_steps(self, n_steps: int) -> list[int]:
        return [self.step] if self.step < n_steps else []

    def apply(self, P: np.ndarray, step: int, rng: np.random.Generator, layout: GridLayout | None) -> None:
        cells = _cells(self.cells, layout)
        if self.mode == "derange-actions":
            for s in cells:
                P[s] = P[s, random_derangement(P.shape[1], rng)]
        else:
            sigma = random_derangement(len(cells), rng)
            S = P.shape[0]
            if self.frame == "absolute":
                P[list(cells)] = P[[cells[i] for i in sigma]]
                return
            if layout is None:
                raise ValueError("`frame`='relative' needs a grid layout; use frame='absolute'")
            rel = [to_relative(P[s], s, layout.shape) for s in cells]
            for i, s in enumerate(cells):
                P[s] = from_relative(rel[sigma[i]], s, layout.shape, S)


@dataclass(frozen=True)
class PeriodicChange:
    """A change every `period` steps (setting iii: 200): the transition distributions of two
    uniformly chosen distinct red cells are swapped, whole (``frame="absolute"``, default) or in
    the frame of relative moves (``frame="relative"``)."""

    period: int
    """Steps between two swaps (the experiment's `period`: no default here, the experiment config holds it)."""
    cells: tuple[int, ...] | None = None
    frame: Literal["absolute", "relative"] = "absolute"
    name: str = "periodic-change"

    def __post_init__(self) -> None:
        if self.period < 1:
            raise ValueError(f"`period` must be a positive integer; got {self.period}")
        _check_frame(self.frame)

    def change_steps(self, n_steps: int) -> list[int]:
        return list(range(self.period, n_steps, self.period))

    def apply(self, P: np.ndarray, step: int, rng: np.random.Generator, layout: GridLayout | None) -> None:
        cells = _cells(self.cells, layout)
        if len(cells) < 2:
            raise ValueError("`cells`: a swap needs at least two red cells")
        i, j = rng.choice(len(cells), size=2, replace=False)
        _swap_states(P, cells[i], cells[j], layout, self.frame)


Schedule = Stationary | SingleChange | PeriodicChange
