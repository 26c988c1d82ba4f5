"""The one run loop: a world, a change schedule, agents, runs and steps -> per-step arrays.

Randomness is explicit and keyed (`seed_sequence`): the world of a run, its
environment draws and its changes depend only on ``(root seed, run index)``; an
agent's draws only on ``(root seed, agent name, run index)`` (its uniforms from the
"agent" stream; an agent that needs other variates, such as BEB's posterior draws,
gets one generator per run from the "agent-draws" stream).  Every array a run
touches is its own slice of the batch and every iterative computation stops on
the run's own residual, so run ``i`` of a batch of 20 is bit-identical to run
``i`` computed alone.
"""

from __future__ import annotations

import sys
import time
import zlib
from dataclasses import dataclass, field, fields
from typing import Any, Sequence, cast, overload

import numpy as np

from ..agents import Agent, AgentConfig
from ..agents.planners import PolicyIteration, kernels
from ..agents.planners import policy_evaluation as compiled_policy_evaluation
from ..agents.slots import check_slot_run, make_world_agent
from ..world.gridworld import GridConfig, make_gridworld
from ..world.mdp import TabularMDP, expected_reward
from ..world.schedules import Schedule, Stationary
from ..world.slots import SlotWorld
from .config import ExperimentConfig

__all__ = ["seed_sequence", "run_experiment", "RunResult", "RunSpec", "STREAMS", "worlds_for_runs"]

#: Stream codes of the keyed seed sequences.
STREAMS = {"world": 0, "env": 1, "changes": 2, "agent": 3, "agent-draws": 4}


def seed_sequence(root: int, stream: str, *key: int | str) -> np.random.SeedSequence:
    """The seed sequence of one stream: ``SeedSequence(root, spawn_key=(stream, *key))``;
    strings in `key` (agent names) enter as their CRC-32, so adding an agent never
    shifts another agent's numbers."""
    ints = [zlib.crc32(k.encode()) if isinstance(k, str) else int(k) for k in key]
    return np.random.SeedSequence(int(root), spawn_key=(STREAMS[stream], *ints))


def _rng(seq: np.random.SeedSequence) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(seq))


@dataclass
class RunResult:
    """Per-step arrays of one experiment, each shaped (agent, run, step).

    ``policy_value_error`` is (agent, run, n_evals), measured after the steps
    ``eval_steps`` (1-based step counts).

    Measures (per step, per run)
    ----------------------------
    reward_ext : reward received on arrival (the paper's cumulative reward is its cumsum).
    reward_int : the agent's internal reward (BBN: entropy change; zeta agents: zeta of
        the visited pair; 0 for the others).
    transition_error_l1 : ``mean over all (s, a) of sum_s' |P(s,a,s') - p_hat(s,a,s')|``
        against the *current* true P; an unvisited pair counts with the uniform p_hat
        (``RunSpec.l1_pairs="visited"``: the mean over the pairs the run has tried instead).
    policy_value_error : ``V*(s0) - V^pi(s0)`` in the current true MDP, pi the optimal
        policy of the agent's learned MDP (p_hat, r_hat); >= 0.

    Both model measures are NaN for a model-free agent (its ``learned_model()`` is None,
    `bbn.agents.protocol.Agent`): not defined, rather than a value that reads as a model.

    The size of each change of the true world, the same for every agent (run, change):
    ``change_l1_all`` the mean over all (s, a) of ``sum_s' |P_after - P_before|``, and
    ``change_l1_changed`` that mean over the pairs the change moved.
    """

    agents: list[str]
    reward_ext: np.ndarray
    reward_int: np.ndarray
    transition_error_l1: np.ndarray
    policy_value_error: np.ndarray
    eval_steps: np.ndarray
    change_steps: np.ndarray
    runs: np.ndarray
    change_l1_all: np.ndarray
    change_l1_changed: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "agents": np.array(self.agents),
            "reward_ext": self.reward_ext,
            "reward_int": self.reward_int,
            "transition_error_l1": self.transition_error_l1,
            "policy_value_error": self.policy_value_error,
            "eval_steps": self.eval_steps,
            "change_steps": self.change_steps,
            "runs": self.runs,
            "change_l1_all": self.change_l1_all,
            "change_l1_changed": self.change_l1_changed,
        }


# for the checker: without a given world, every world is a generated (dense) one
@overload
def worlds_for_runs(
    runs: Sequence[int],
    seed: int,
    *,
    world: None,
    world_per_run: bool,
    grid: GridConfig,
    worlds: Sequence[TabularMDP] | None = None,
) -> tuple[list[TabularMDP], list[int]]: ...
@overload
def worlds_for_runs(
    runs: Sequence[int],
    seed: int,
    *,
    world: TabularMDP | SlotWorld | None,
    world_per_run: bool,
    grid: GridConfig,
    worlds: Sequence[TabularMDP] | None = None,
) -> tuple[list[TabularMDP | SlotWorld], list[int]]: ...
def worlds_for_runs(
    runs: Sequence[int],
    seed: int,
    *,
    world: TabularMDP | SlotWorld | None,
    world_per_run: bool,
    grid: GridConfig,
    worlds: Sequence[TabularMDP] | None = None,
) -> tuple[list[TabularMDP] | list[TabularMDP | SlotWorld], list[int]]:
    """The world of each run and the number of draws it took (0 for a given world).

    `worlds`: a given list of worlds; run ``r`` uses ``worlds[r % len(worlds)]`` (they must
    share their states, actions, start, horizon and layout)."""
    if worlds is not None:
        if world is not None or world_per_run:
            raise ValueError("`worlds` cannot be combined with `world` or `world_per_run`")
        worlds = list(worlds)
        if not worlds:
            raise ValueError("`worlds` must hold at least one world")
        w0 = worlds[0]
        for w in worlds[1:]:
            if (w.P.shape, w.start, w.horizon, w.layout) != (w0.P.shape, w0.start, w0.horizon, w0.layout):
                raise ValueError("`worlds` must share their shape, start, horizon and layout")
        return [worlds[int(r) % len(worlds)] for r in runs], [0] * len(runs)
    if world is not None:
        if world_per_run:
            raise ValueError("`world_per_run` cannot be combined with a given `world`")
        return [world] * len(runs), [0] * len(runs)
    if not world_per_run:
        mdp, n = make_gridworld(_rng(seed_sequence(seed, "world", 0)), grid)
        return [mdp] * len(runs), [n] * len(runs)
    out = [make_gridworld(_rng(seed_sequence(seed, "world", 1, r)), grid) for r in runs]
    return [m for m, _ in out], [n for _, n in out]


def _progress(total: int, enabled: bool, desc: str):
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover - tqdm is pinned in environment.txt
        return None
    return tqdm(total=total, desc=desc, unit="step", leave=False, mininterval=0.5)


#: The experiment defaults the run loop shares with `ExperimentConfig` (their one source).
_DEFAULT: dict[str, Any] = {f.name: f.default for f in fields(ExperimentConfig)}


@dataclass(frozen=True, eq=False)
class RunSpec:
    """How the one run loop runs (`run_experiment`): the sizes, the seed and the schedule of an
    experiment, its world(s), and the engine-only options.  The sizes and the seed default to
    `ExperimentConfig`'s; `bbn.engine.experiments.compute` builds a spec from a config."""

    n_runs: int = _DEFAULT["n_runs"]
    """Runs ``0..n_runs-1`` (or the explicit `runs`)."""
    n_steps: int = _DEFAULT["n_steps"]
    """Steps per run."""
    seed: int = _DEFAULT["seed"]
    """The root seed of the experiment."""
    schedule: Schedule = Stationary()
    """When and how the true world changes."""
    world: TabularMDP | SlotWorld | None = None
    """A given world for every run; by default one grid world is generated from `seed` (or one per
    run with `world_per_run`).  A `bbn.world.slots.SlotWorld` (successor slots, for large worlds)
    runs the slot implementations of the agents (`bbn.agents.slots.SLOT_AGENTS`, same names and
    random streams as their dense twins); it must be stationary and run with ``measure=False``."""
    world_per_run: bool = _DEFAULT["world_per_run"]
    """Each run on its own generated world."""
    grid: GridConfig = GridConfig()
    """The generated grid world's configuration."""
    eval_every: int = _DEFAULT["eval_every"]
    """The policy value error is measured after every `eval_every` steps."""
    worlds: Sequence[TabularMDP] | None = None
    """A list of given worlds instead: run ``r`` uses ``worlds[r % len(worlds)]``."""
    eval_gamma: float = 0.95
    """Discount of the policy value error (the paper's gamma)."""
    runs: Sequence[int] | np.ndarray | None = None
    """Explicit run indices (e.g. ``[7]`` computes run 7 alone)."""
    progress: bool | None = None
    """A tqdm bar; default: on when stderr is a terminal."""
    keep_agents: bool = False
    """Keep the final agents and true models in ``meta`` (for tests)."""
    measure: bool = True
    """Compute the transition and policy value errors (False: rewards only, for the benchmark of
    the agents themselves)."""
    l1_pairs: str = _DEFAULT["l1_pairs"]
    """The pairs the transition error averages over: "all" or "visited" (those the run has tried)."""


def run_experiment(agents: Sequence[tuple[str, AgentConfig | None]], spec: RunSpec = RunSpec()) -> RunResult:
    """Run every agent on every run and return per-step arrays (agent, run, step; see `RunResult`).

    Parameters
    ----------
    agents : (name, config) pairs; ``config=None`` means the registered defaults.
    spec : the sizes, seed, schedule, world(s) and options of the run (`RunSpec`).
    """
    n_runs, n_steps, eval_every, runs = spec.n_runs, spec.n_steps, spec.eval_every, spec.runs
    schedule, world, world_per_run, measure = spec.schedule, spec.world, spec.world_per_run, spec.measure
    run_ids = _run_indices(n_runs, n_steps, eval_every, runs)
    T = int(n_steps)
    if isinstance(world, SlotWorld):  # the slot layout's limits, checked before any work
        check_slot_run(world, n_changes=len(schedule.change_steps(T)), world_per_run=world_per_run, measure=measure)
    worlds, n_draws = worlds_for_runs(
        list(run_ids), spec.seed, world=world, world_per_run=world_per_run, grid=spec.grid, worlds=spec.worlds
    )
    if spec.l1_pairs not in ("all", "visited"):
        raise ValueError(f"`l1_pairs` must be 'all' or 'visited'; got {spec.l1_pairs!r}")
    plan = RunPlan(worlds, n_draws, run_ids, T, spec.seed, schedule, eval_every, spec.eval_gamma)
    plan.l1_pairs = spec.l1_pairs
    res = plan.empty_result([n for n, _ in agents])
    bar = _progress(len(agents) * T, sys.stderr.isatty() if spec.progress is None else spec.progress, schedule.name)
    kept: list[tuple[Any, np.ndarray]] = []
    t0 = time.perf_counter()
    for k, (name, config) in enumerate(agents):
        agent, truth = _run_agent(plan, k, name, config, res, measure, bar)
        if spec.keep_agents:
            kept.append((agent, truth.P))
    if bar is not None:
        bar.close()
    res.meta = plan.meta(time.perf_counter() - t0, kept if spec.keep_agents else None)
    return res


def _run_agent(
    plan: RunPlan, k: int, name: str, config: AgentConfig | None, res: RunResult, measure: bool, bar: Any
) -> tuple[Agent, _TrueWorlds]:
    """Agent `k` of `res` (`name`, `config`) over every run and step; its arrays are filled in `res`."""
    agent = _build_agent(plan, name, config)
    truth = _TrueWorlds(plan)
    l1, pve = res.transition_error_l1[k], res.policy_value_error[k]
    if not measure:
        measures = _NoMeasures()
    elif agent.learned_model() is None:  # a model-free agent: its model measures are not defined
        l1[...], pve[...] = np.nan, np.nan
        measures = _NoMeasures()
    else:
        measures = _Measures(plan, agent, truth, l1, pve)
    _loop(plan, agent, truth, measures, _Streams(plan, name, agent), res.reward_ext[k], res.reward_int[k], bar)
    return agent, truth


def _run_indices(n_runs: int, n_steps: int, eval_every: int, runs: Sequence[int] | np.ndarray | None) -> np.ndarray:
    """The run indices of the batch, after checking the sizes (ValueError naming the field)."""
    if int(n_runs) != n_runs or n_runs < 1:
        raise ValueError(f"`n_runs` must be a positive integer; got {n_runs}")
    if int(n_steps) != n_steps or n_steps < 1:
        raise ValueError(f"`n_steps` must be a positive integer; got {n_steps}")
    if int(eval_every) != eval_every or eval_every < 1:
        raise ValueError(f"`eval_every` must be a positive integer; got {eval_every}")
    return np.arange(n_runs) if runs is None else np.asarray(runs, dtype=int)


class RunPlan:
    """What every agent of one experiment shares: the runs' true worlds as one batch, the steps,
    the change and evaluation steps.  ``world`` (the first run's) carries the layout: its
    `cumulative` and `next_state` serve the whole batch (the runs' worlds share it)."""

    def __init__(
        self,
        worlds: Sequence[TabularMDP | SlotWorld],
        n_draws: list[int],
        run_ids: np.ndarray,
        T: int,
        seed: int,
        schedule: Schedule,
        eval_every: int,
        eval_gamma: float,
    ) -> None:
        self.worlds, self.n_draws, self.world = worlds, n_draws, worlds[0]
        self.base_P = np.stack([w.P for w in worlds])  # (R, S, A, K): K = S dense, the K slots of a SlotWorld
        self.state_rewards = np.stack([w.R for w in worlds])  # (R, S)
        self.start, self.horizon, self.layout = self.world.start, self.world.horizon, self.world.layout
        self.n_runs, self.n_states, self.n_actions, _ = self.base_P.shape
        self.run_ids, self.T, self.seed, self.schedule = run_ids, T, seed, schedule
        self.changes = schedule.change_steps(T)
        self.eval_steps = np.arange(eval_every, T + 1, eval_every)
        self.eval_gamma = eval_gamma
        self.l1_pairs = "all"

    def change_sizes(self) -> tuple[np.ndarray, np.ndarray]:
        """``(change_l1_all, change_l1_changed)`` (run, change) of `RunResult`: the schedule replayed
        on the runs' worlds with the runs' own change streams, exactly as every agent meets it."""
        n = len(self.changes)
        size_all, size_changed = np.zeros((self.n_runs, n)), np.zeros((self.n_runs, n))
        rngs = [_rng(seed_sequence(self.seed, "changes", r)) for r in self.run_ids]
        for j in range(self.n_runs):
            P = self.base_P[j].copy()
            for c, t in enumerate(self.changes):
                before = P.copy()
                self.schedule.apply(P, t, rngs[j], self.layout)
                d = np.abs(P - before).sum(axis=-1)  # (S, A)
                size_all[j, c] = d.mean()
                size_changed[j, c] = d[d > 0].mean() if (d > 0).any() else 0.0
        return size_all, size_changed

    def meta(self, wall_time_s: float, kept: list[tuple[Any, np.ndarray]] | None) -> dict[str, Any]:
        """The ``meta`` of the result (``final``: the kept agents and true models, if any)."""
        meta = {
            "wall_time_s": wall_time_s,
            "world_draws": self.n_draws,
            "worlds": self.worlds,  # the world of each run (experiments.run stores them beside the data)
            "n_states": self.n_states,
            "n_actions": self.n_actions,
            "start": self.start,
            "horizon": self.horizon,
        }
        if kept is not None:
            meta["final"] = kept
        return meta

    def empty_result(self, names: list[str]) -> RunResult:
        """A `RunResult` of zeros for agents `names` (filled agent by agent)."""
        shape = (len(names), self.n_runs, self.T)
        size_all, size_changed = self.change_sizes()
        return RunResult(
            agents=names,
            reward_ext=np.zeros(shape),
            reward_int=np.zeros(shape),
            transition_error_l1=np.zeros(shape),
            policy_value_error=np.zeros(shape[:2] + self.eval_steps.shape),
            eval_steps=self.eval_steps,
            change_steps=np.array(self.changes, dtype=int),
            runs=self.run_ids,
            change_l1_all=size_all,
            change_l1_changed=size_changed,
        )


def _build_agent(plan: RunPlan, name: str, config: AgentConfig | None) -> Agent:
    """Agent `name` in the layout of the plan's world, with the extras it declares it needs
    (`bbn.agents.protocol.Agent`: every capability has a default, so nothing is probed)."""
    agent: Agent = make_world_agent(name, config, plan.n_runs, plan.world)
    if agent.needs_rngs:  # e.g. BEB's posterior draws: one generator per run
        agent.set_rngs([_rng(seed_sequence(plan.seed, "agent-draws", name, r)) for r in plan.run_ids])
    if agent.needs_true_model:  # e.g. BEB's informative prior (Re23)
        agent.set_true_model(plan.base_P)
    return agent


class _Streams:
    """The keyed random numbers of one agent's runs: environment uniforms ``env_u (T, R)``, the
    agent's uniforms ``agent_u (T, R, n_uniforms)`` and one change generator per run."""

    def __init__(self, plan: RunPlan, name: str, agent: Agent) -> None:
        seed, T, run_ids = plan.seed, plan.T, plan.run_ids
        n_u = agent.n_uniforms
        self.env_u = np.stack([_rng(seed_sequence(seed, "env", r)).random(T) for r in run_ids], axis=1)
        self.agent_u = np.stack([_rng(seed_sequence(seed, "agent", name, r)).random((T, n_u)) for r in run_ids], axis=1)
        self.change_rngs = [_rng(seed_sequence(seed, "changes", r)) for r in run_ids]


class _TrueWorlds:
    """One agent's copy of the runs' true worlds (the schedule changes it) and its sampler."""

    def __init__(self, plan: RunPlan) -> None:
        self.plan = plan
        self.P = plan.base_P.copy()
        self.cum = plan.world.cumulative(self.P)
        self._runs = np.arange(plan.n_runs)
        self._next_state = plan.world.next_state

    def change(self, t: int, rngs: list[np.random.Generator]) -> None:
        """Apply the schedule's change before step `t` to every run's world."""
        for j in range(self.plan.n_runs):
            self.plan.schedule.apply(self.P[j], t, rngs[j], self.plan.layout)
        self.cum = self.plan.world.cumulative(self.P)

    def step(self, s: np.ndarray, a: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The next state of each run: next-state index ``#{k : cum[s, a, k] <= u}``, then its state."""
        k = (self.cum[self._runs, s, a] <= u[:, None]).sum(axis=1)
        return self._next_state(s, k)


class _NoMeasures:
    """``measure=False``: rewards only."""

    def refresh(self) -> None:
        """Nothing to recompute after a change."""

    def record(self, t: int, s: np.ndarray, a: np.ndarray) -> None:
        """Nothing to measure after step `t` (the pairs `s`, `a` of the runs)."""


class _Measures(_NoMeasures):
    """The transition error (every step) and policy value error (every `eval_every` steps) of one
    agent against the current true worlds (dense layout), written into `l1 (R, T)` and `pve (R, n_evals)`."""

    _NO_ROWS = np.zeros(0, dtype=np.int64)  # `changed_rows` None: every row

    def __init__(self, plan: RunPlan, agent: Agent, truth: _TrueWorlds, l1: np.ndarray, pve: np.ndarray) -> None:
        self.plan, self.agent, self.truth, self.l1, self.pve = plan, agent, truth, l1, pve
        R, S, A = plan.n_runs, plan.n_states, plan.n_actions
        self._P_f = truth.P.reshape(R * S * A, S)  # a view: follows the schedule's changes
        # the compiled planner (`bbn.agents.planners`: the decisions of `bbn.world.mdp.policy_iteration`,
        # same tie rule and tolerance) of the true worlds (V*) and of the learned models (pi)
        self._v_planner, self._pi_planner = PolicyIteration(R, S, A), PolicyIteration(R, S, A)
        self._pi_evaluator = PolicyIteration(R, S, A)  # the learned policies in the true worlds
        self._pi_eval = np.zeros((R, S), dtype=np.intp)
        self._e = 0  # the next evaluation
        self._l1_errors = kernels().l1_errors
        # l1_pairs "visited": the pairs each run has tried, kept by the measure itself (`record`)
        self.tried = np.zeros((R, S * A), dtype=bool) if plan.l1_pairs == "visited" else None
        self._runs = np.arange(R)
        self.refresh()

    def refresh(self) -> None:
        """V* and the per-pair L1 errors of the current true worlds (at the start and after a change)."""
        P, gamma = self.truth.P, self.plan.eval_gamma
        self.r_sa = expected_reward(P, self.plan.state_rewards)
        R, S, A = self.plan.n_runs, self.plan.n_states, self.plan.n_actions
        pi_star, _ = self._v_planner.plan(P.reshape(R * S * A, S), self.r_sa, np.zeros((R, S), dtype=np.intp), gamma)
        v_star = compiled_policy_evaluation(P, self.r_sa, pi_star, gamma)  # exact V* of the current world
        self.pi_star = pi_star
        self.v_star0 = v_star[:, self.plan.start]
        p_hat, _ = cast(tuple[np.ndarray, np.ndarray], self.agent.learned_model())  # not None: `_run_agent` checked
        self.err = np.abs(p_hat - P).sum(axis=-1)  # (R, S, A) L1 error of each pair
        self._err_f = self.err.reshape(-1)

    def record(self, t: int, s: np.ndarray, a: np.ndarray) -> None:
        """After step `t`, in which each run tried the pair (`s`, `a`): only the rows `changed_rows` of
        the learned model changed (None: any)."""
        plan, agent = self.plan, self.agent
        if self.tried is not None:
            self.tried[self._runs, s * plan.n_actions + a] = True
        rows = agent.changed_rows
        p_hat_f = cast(tuple[np.ndarray, np.ndarray], agent.learned_model())[0].reshape(self._P_f.shape)
        # err[rows] = |p_hat - P| summed over s', then l1[:, t] = each run's mean, in one compiled call
        # (numpy's operations in numpy's order: the bits of the numpy expressions)
        self._l1_errors(p_hat_f, self._P_f, self._NO_ROWS if rows is None else rows, self._err_f, self.l1, t)
        if self.tried is not None:  # the mean over the tried pairs instead (at least the one just visited)
            self.l1[:, t] = (self.err.reshape(self.tried.shape) * self.tried).sum(axis=1) / self.tried.sum(axis=1)
        if self._e < len(plan.eval_steps) and t + 1 == plan.eval_steps[self._e]:
            p_hat, r_hat = cast(tuple[np.ndarray, np.ndarray], agent.learned_model())
            gamma = plan.eval_gamma
            self._pi_eval, _ = self._pi_planner.plan(p_hat.reshape(self._P_f.shape), r_hat, self._pi_eval, gamma)
            v_pi = self._pi_evaluator.evaluate(self._P_f, self.r_sa, self._pi_eval, gamma)  # ... in the true MDP
            # the policy that gave V* has exactly V* (the cached evaluation of another route would
            # only add rounding noise around 0)
            optimal = (self._pi_eval == self.pi_star).all(axis=1)
            self.pve[:, self._e] = np.where(optimal, 0.0, self.v_star0 - v_pi[:, plan.start])
            self._e += 1


def _loop(
    plan: RunPlan,
    agent: Agent,
    truth: _TrueWorlds,
    measures: _NoMeasures,
    streams: _Streams,
    rew: np.ndarray,
    rint: np.ndarray,
    bar: Any,
) -> None:
    """The steps of one agent, every run at once; rewards into `rew`, `rint` (R, T)."""
    runs, change_set, horizon, state_rewards = (
        np.arange(plan.n_runs),
        set(plan.changes),
        plan.horizon,
        plan.state_rewards,
    )
    act, update, step, record = agent.act, agent.update, truth.step, measures.record  # bound once: per-step cost
    agent_u, env_u = streams.agent_u, streams.env_u
    s = np.full(plan.n_runs, plan.start, dtype=np.intp)
    for t in range(plan.T):
        if t in change_set:  # the world changes before step t
            truth.change(t, streams.change_rngs)
            measures.refresh()
        a = act(s, agent_u[t], t)  # 1. act
        s_next = step(s, a, env_u[t])  # 2. the world moves
        r = state_rewards[runs, s_next]  # reward on arrival
        update(s, a, r, s_next, t)  # 3. learn and plan
        rew[:, t] = r
        rint[:, t] = agent.internal_reward
        record(t, s, a)  # 4. measure
        s = s_next  # 5. next state; a new episode every `horizon` steps
        if (t + 1) % horizon == 0:
            s = np.full(plan.n_runs, plan.start, dtype=np.intp)
        if bar is not None and (t + 1) % 100 == 0:
            bar.update(100)
    if bar is not None:
        bar.update(plan.T % 100)
