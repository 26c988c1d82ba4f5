"""Timing helpers for ``notebooks/07_scaling.ipynb``: BBN's cost under bounded branching.

`time_per_agent_step` (through the one run loop), `scaling_sweep` (every series of
`Series` at every size) and `loglog_slope` (OLS slope of log time on log S with a
Student-t interval).  The worlds are in `bbn.world.slots`, the agents in `bbn.agents.slots`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Sequence, cast

import numpy as np
import scipy.stats

from ..agents.slots import array_bytes
from ..world.mdp import TabularMDP
from ..world.slots import SlotWorld, make_large_gridworld
from .runner import RunSpec, run_experiment

__all__ = ["time_per_agent_step", "StepRule", "Series", "ScalingTimings", "scaling_sweep", "LogLogFit", "loglog_slope"]


# --- timing ------------------------------------------------------------------------------------


def time_per_agent_step(
    agent: str,
    world: SlotWorld | TabularMDP,
    n_runs: int,
    n_steps: int,
    repeats: int = 3,
    *,
    config: Any = None,
    seed: int = 0,
    record: dict[str, Any] | None = None,
) -> np.ndarray:
    """Wall time per agent-step (seconds) of `agent` on `world`, one value per repeat.

    An agent-step is one run advancing one step (action, world step, update and planning),
    timed through the one run loop (`bbn.engine.runner.run_experiment`, ``measure=False``).  Each
    repeat times a run of `n_steps` steps and one of 1 step, and divides the difference by
    ``n_runs * (n_steps - 1)``: the set-up (agent arrays, random streams and, on dense worlds,
    the runner's exact V* of the true world) is not counted.  The representation follows
    the world: dense agents on a `TabularMDP`, `SLOT_AGENTS` on a `SlotWorld`.  When `record`
    is a dict, ``record["agent"]`` receives the agent of the last long run (for diagnostics).
    """
    if int(n_steps) != n_steps or n_steps < 2:
        raise ValueError(f"`n_steps` must be an integer >= 2; got {n_steps}")
    if int(repeats) != repeats or repeats < 1:
        raise ValueError(f"`repeats` must be a positive integer; got {repeats}")

    def wall(steps: int) -> float:
        t0 = time.perf_counter()
        res = run_experiment(
            [(agent, config)],
            RunSpec(
                n_runs=n_runs,
                n_steps=steps,
                seed=seed,
                world=world,
                progress=False,
                measure=False,
                keep_agents=record is not None,
            ),
        )
        elapsed = time.perf_counter() - t0
        if record is not None and steps == n_steps:
            record["agent"] = res.meta["final"][0][0]
        return elapsed

    out = np.empty(repeats)
    for j in range(repeats):
        out[j] = (wall(n_steps) - wall(1)) / (n_runs * (n_steps - 1))
    return out


@dataclass(frozen=True)
class StepRule:
    """Steps per timing: ``clip(work / (n_runs * S**power), min_steps, max_steps)``.

    For an agent whose cost per step does not change over a run (BBN: one sweep per step),
    fewer steps at large S measure the same quantity in less time; an agent whose cost
    depends on how far it has learned (zeta-R-Max: sweeps per step) needs the same number of
    steps at every size (``min_steps == max_steps``).
    """

    min_steps: int
    """Fewest steps of a timing (>= 2)."""
    max_steps: int
    """Most steps of a timing."""
    work: float = float("inf")
    """Budget of ``n_runs * steps * S**power`` per timing (inf: always `max_steps`)."""
    power: float = 1.0
    """Exponent of S in the budget (1 for slot agents, 2 for dense ones)."""

    def __post_init__(self) -> None:
        if not 2 <= self.min_steps <= self.max_steps:
            raise ValueError(f"`min_steps` must be in [2, max_steps]; got {self.min_steps}, {self.max_steps}")

    def steps(self, n_states: int, n_runs: int) -> int:
        if not np.isfinite(self.work):
            return int(self.max_steps)
        return int(np.clip(round(self.work / (n_runs * float(n_states) ** self.power)), self.min_steps, self.max_steps))


@dataclass(frozen=True)
class Series:
    """One line of the scaling figure: an agent in one representation."""

    label: str
    """Display and file key, e.g. ``"bbn (slot)"``."""
    agent: str
    """Agent name (`SLOT_AGENTS` for slot worlds, `bbn.agents.REGISTRY` for dense ones)."""
    dense: bool
    """Run on ``world.to_dense()`` with the dense agent instead of the slot world."""
    max_states: tuple[tuple[int, int], ...]
    """(n_runs, largest S timed) pairs; sizes above are skipped (NaN)."""
    steps: StepRule
    """Steps per timing."""

    def largest(self, n_runs: int) -> int:
        return dict(self.max_states).get(n_runs, 0)


@dataclass
class ScalingTimings:
    """Raw timings of `scaling_sweep` (seconds per agent-step) and what was run.

    ``times (series, runs, sizes, repeats)``, NaN where a size was skipped; ``steps``,
    ``sweeps_per_step`` (value-iteration sweeps per run and step of zeta-R-Max, NaN otherwise),
    ``states_visited`` (states with a tried action, mean over runs) and ``agent_bytes`` (bytes of
    the agent's arrays, `array_bytes`) are ``(series, runs, sizes)`` and describe the last repeat.
    """

    series: list[str]
    runs: np.ndarray
    sides: np.ndarray
    n_states: np.ndarray
    times: np.ndarray
    steps: np.ndarray
    sweeps_per_step: np.ndarray
    states_visited: np.ndarray
    agent_bytes: np.ndarray
    wall_time_s: float

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "series": np.array(self.series),
            "runs": self.runs,
            "sides": self.sides,
            "n_states": self.n_states,
            "times": self.times,
            "steps": self.steps,
            "sweeps_per_step": self.sweeps_per_step,
            "states_visited": self.states_visited,
            "agent_bytes": self.agent_bytes,
        }


def scaling_sweep(
    sides: Sequence[int],
    series: Sequence[Series],
    runs: Sequence[int],
    repeats: int,
    *,
    world_seed: int = 0,
    seed: int = 0,
    progress: bool = False,
) -> ScalingTimings:
    """Time every series on square `make_large_gridworld` grids of each side (one world per size,
    drawn from `world_seed`), with `time_per_agent_step` for each entry of `runs`."""
    shape = (len(series), len(runs), len(sides))
    times = np.full(shape + (repeats,), np.nan)
    steps = np.zeros(shape, dtype=int)
    sweeps = np.full(shape, np.nan)
    visited = np.full(shape, np.nan)
    nbytes = np.zeros(shape, dtype=np.int64)
    t0 = time.perf_counter()
    for j, side in enumerate(sides):
        world = make_large_gridworld(side, side, seed=world_seed)
        S = world.n_states
        needs_dense = any(x.dense and S <= x.largest(n) for x in series for n in runs)
        dense = world.to_dense(max_states=S) if needs_dense else None
        for i, x in enumerate(series):
            for r, n_runs in enumerate(runs):
                if S > x.largest(n_runs):
                    continue
                steps[i, r, j] = x.steps.steps(S, n_runs)
                rec: dict[str, Any] = {}
                times[i, r, j] = time_per_agent_step(
                    x.agent,
                    cast(TabularMDP, dense) if x.dense else world,
                    n_runs,
                    steps[i, r, j],
                    repeats,
                    seed=seed,
                    record=rec,
                )
                agent = rec["agent"]
                if hasattr(agent, "run_sweeps"):
                    sweeps[i, r, j] = agent.run_sweeps / (n_runs * steps[i, r, j])
                visited[i, r, j] = (agent.n_sa.sum(axis=2) > 0).sum() / n_runs
                nbytes[i, r, j] = array_bytes(agent)
                if progress:
                    print(
                        f"{x.label:<20} {n_runs:>3} runs  S = {S:>6}: {1e6 * np.median(times[i, r, j]):9.1f} us "
                        f"per agent-step ({steps[i, r, j]} steps)",
                        flush=True,
                    )
                del agent, rec
        del world, dense
    return ScalingTimings(
        list(x.label for x in series),
        np.asarray(runs),
        np.asarray(sides),
        np.asarray(sides) ** 2,
        times,
        steps,
        sweeps,
        visited,
        nbytes,
        time.perf_counter() - t0,
    )


@dataclass(frozen=True)
class LogLogFit:
    """OLS fit ``log t = intercept + slope * log S`` (natural logs) with a t interval on the slope."""

    slope: float
    stderr: float
    low: float
    high: float
    intercept: float
    n_points: int
    confidence: float

    def predict(self, n_states: np.ndarray) -> np.ndarray:
        """Fitted time at `n_states`."""
        return np.exp(self.intercept) * np.asarray(n_states, dtype=float) ** self.slope

    def __str__(self) -> str:
        return (
            f"slope {self.slope:.2f} [{self.low:.2f}, {self.high:.2f}] "
            f"({100 * self.confidence:.0f}% CI, {self.n_points} points)"
        )


def loglog_slope(n_states: Sequence[float], times: np.ndarray, *, confidence: float = 0.95) -> LogLogFit:
    """Slope of log time against log S, with a Student-t interval (`n - 2` degrees of freedom).

    Parameters
    ----------
    n_states : (n_sizes,) number of states of each size.
    times : (n_sizes, repeats) timings; every finite entry is one point of the regression
        (NaN entries, e.g. sizes not measured, are left out).

    The interval is ``slope +/- t_{(1 + confidence)/2, n-2} * stderr`` with the standard error
    of `scipy.stats.linregress`: it assumes a power law with independent log-normal noise;
    curvature of the true cost (a constant per-step overhead at small S) widens it.

    >>> fit = loglog_slope([10, 100, 1000], np.array([[1e-5, 1.1e-5], [1e-4, 0.9e-4], [1e-3, 1.05e-3]]))
    >>> round(fit.slope, 1), fit.low < 1 < fit.high
    (1.0, True)
    """
    if not 0 < confidence < 1:
        raise ValueError(f"`confidence` must be in (0, 1); got {confidence}")
    S = np.asarray(n_states, dtype=float)
    times = np.asarray(times, dtype=float)
    if times.ndim == 1:
        times = times[:, None]
    if times.shape[0] != S.shape[0]:
        raise ValueError(f"`times` must have one row per size ({S.shape[0]}); got shape {times.shape}")
    x = np.broadcast_to(np.log(S)[:, None], times.shape)
    ok = np.isfinite(times) & (times > 0)
    if ok.sum() < 3 or np.unique(x[ok]).size < 2:
        raise ValueError("`times`: need at least 3 positive timings over at least 2 sizes")
    res = scipy.stats.linregress(x[ok], np.log(times[ok]))
    n = int(ok.sum())
    half = scipy.stats.t.ppf(0.5 + confidence / 2, n - 2) * res.stderr
    return LogLogFit(
        float(res.slope),
        float(res.stderr),
        float(res.slope - half),
        float(res.slope + half),
        float(res.intercept),
        n,
        confidence,
    )
