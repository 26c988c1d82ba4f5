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
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..agents import AgentConfig, make_agent
from ..world.gridworld import GridConfig, make_gridworld
from ..world.mdp import TabularMDP, expected_reward, policy_evaluation, policy_iteration
from ..world.schedules import Schedule, Stationary
from ..world.slots import SlotWorld
from ..agents.slots import check_slot_run, make_slot_agent

__all__ = ["seed_sequence", "run_experiment", "RunResult", "STREAMS", "worlds_for_runs"]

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
    """

    agents: list[str]
    reward_ext: np.ndarray
    reward_int: np.ndarray
    transition_error_l1: np.ndarray
    policy_value_error: np.ndarray
    eval_steps: np.ndarray
    change_steps: np.ndarray
    runs: np.ndarray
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
        }


def worlds_for_runs(
    runs: Sequence[int], seed: int, *, world: TabularMDP | None, world_per_run: bool, grid: GridConfig,
    worlds: Sequence[TabularMDP] | None = None,
) -> tuple[list[TabularMDP], list[int]]:
    """The world of each run and the number of draws it took (0 for a given world).

    `worlds`: a given list of worlds; run ``r`` uses ``worlds[r % len(worlds)]`` (they must
    share their states, actions, start, horizon and layout)."""
    if worlds is not None:
        if world is not None or world_per_run:
            raise ValueError("`worlds` cannot be combined with `--world` or `--world-per-run`")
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
            raise ValueError("`world_per_run` cannot be combined with a given `--world` file")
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


def run_experiment(
    agents: Sequence[tuple[str, AgentConfig | None]],
    *,
    n_runs: int = 20,
    n_steps: int = 3000,
    seed: int = 0,
    schedule: Schedule = Stationary(),
    world: TabularMDP | SlotWorld | None = None,
    world_per_run: bool = False,
    grid: GridConfig = GridConfig(),
    eval_every: int = 10,
    worlds: Sequence[TabularMDP] | None = None,
    eval_gamma: float = 0.95,
    runs: Sequence[int] | None = None,
    progress: bool | None = None,
    keep_agents: bool = False,
    measure: bool = True,
) -> RunResult:
    """Run every agent on every run and return per-step arrays (agent, run, step).

    Parameters
    ----------
    agents : (name, config) pairs; ``config=None`` means the registered defaults.
    n_runs, n_steps : runs ``0..n_runs-1`` (or the explicit `runs`), steps per run.
    seed : the root seed of the experiment.
    schedule : when and how the true world changes.
    world : a given world for every run; by default one grid world is generated from
        `seed` (or one per run with `world_per_run`).  A `bbn.world.slots.SlotWorld` (successor
        slots, for large worlds) runs the slot implementations of the agents
        (`bbn.agents.slots.SLOT_AGENTS`, same names and random streams as their dense twins);
        it must be stationary and run with ``measure=False``.
    worlds : a list of given worlds instead: run ``r`` uses ``worlds[r % len(worlds)]``.
    eval_every : the policy value error is measured after every `eval_every` steps.
    eval_gamma : discount of the policy value error (the paper's gamma).
    runs : explicit run indices (e.g. ``[7]`` computes run 7 alone).
    progress : a tqdm bar; default: on when stderr is a terminal.
    keep_agents : keep the final agents and true models in ``meta`` (for tests).
    measure : compute the transition and policy value errors (False: rewards only, for
        the benchmark of the agents themselves).

    Measures (per step, per run)
    ----------------------------
    reward_ext : reward received on arrival (the paper's cumulative reward is its cumsum).
    reward_int : the agent's internal reward (BBN: entropy change; zeta agents: zeta of
        the visited pair; 0 for the others).
    transition_error_l1 : ``mean over all (s, a) of sum_s' |P(s,a,s') - p_hat(s,a,s')|``
        against the *current* true P; an unvisited pair counts with the uniform p_hat.
    policy_value_error : ``V*(s0) - V^pi(s0)`` in the current true MDP, pi the optimal
        policy of the agent's learned MDP (p_hat, r_hat); >= 0.
    """
    if int(n_runs) != n_runs or n_runs < 1:
        raise ValueError(f"`runs` must be a positive integer; got {n_runs}")
    if int(n_steps) != n_steps or n_steps < 1:
        raise ValueError(f"`steps` must be a positive integer; got {n_steps}")
    if int(eval_every) != eval_every or eval_every < 1:
        raise ValueError(f"`eval_every` must be a positive integer; got {eval_every}")
    run_ids = np.arange(n_runs) if runs is None else np.asarray(runs, dtype=int)
    R, T = len(run_ids), int(n_steps)
    slot = isinstance(world, SlotWorld)  # bbn.world.slots: next-state axes are the K successor slots
    if slot:
        check_slot_run(world, n_changes=len(schedule.change_steps(T)), world_per_run=world_per_run, measure=measure)
    worlds, n_draws = worlds_for_runs(list(run_ids), seed, world=world, world_per_run=world_per_run, grid=grid,
                                       worlds=worlds)
    base_P = np.stack([w.P for w in worlds])  # (R, S, A, S), or (R, S, A, K) for a slot world
    R_state = np.stack([w.R for w in worlds])  # (R, S)
    start, horizon, layout = worlds[0].start, worlds[0].horizon, worlds[0].layout
    _, S, A, _ = base_P.shape
    changes = schedule.change_steps(T)
    change_set = set(changes)
    eval_steps = np.arange(eval_every, T + 1, eval_every)
    if progress is None:
        progress = sys.stderr.isatty()
    bar = _progress(len(agents) * T, progress, schedule.name)

    out = {k: np.zeros((len(agents), R, T)) for k in ("reward_ext", "reward_int", "transition_error_l1")}
    pve = np.zeros((len(agents), R, len(eval_steps)))
    i = np.arange(R)
    kept: list[tuple[Any, np.ndarray]] = []
    t0 = time.perf_counter()
    for k, (name, config) in enumerate(agents):
        agent = make_slot_agent(name, config, R, world) if slot else make_agent(name, config, R, S, A)
        if getattr(agent, "needs_rngs", False):  # e.g. BEB's posterior draws: one generator per run
            agent.set_rngs([_rng(seed_sequence(seed, "agent-draws", name, r)) for r in run_ids])
        if getattr(agent, "needs_true_model", False):  # e.g. BEB's informative prior (Re23)
            agent.set_true_model(base_P)
        n_u = agent.n_uniforms or A
        env_u = np.stack([_rng(seed_sequence(seed, "env", r)).random(T) for r in run_ids], axis=1)  # (T, R)
        agent_u = np.stack([_rng(seed_sequence(seed, "agent", name, r)).random((T, n_u)) for r in run_ids], axis=1)
        change_rngs = [_rng(seed_sequence(seed, "changes", r)) for r in run_ids]
        P = base_P.copy()
        P_f = P.reshape(R * S * A, P.shape[-1])

        def refresh_world() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            if slot:  # stationary and unmeasured (check_slot_run): only the sampler is needed
                return np.broadcast_to(world.cumulative(), P.shape), None, None, np.zeros((R, S, A))
            cum = np.cumsum(P, axis=-1)
            cum[..., -1] = 1.0  # no draw can fall past the last cell
            r_sa = expected_reward(P, R_state)
            _, v_star = policy_iteration(r_sa, P, eval_gamma)  # exact V* of the current world
            p_hat, _ = agent.learned_model()
            err = np.abs(p_hat - P).sum(axis=-1)  # (R, S, A) L1 error of each pair
            return cum, r_sa, v_star[:, start], err

        cum, r_sa, v_star0, err = refresh_world()
        err_f = err.reshape(-1)
        pi_eval = None
        s = np.full(R, start, dtype=np.intp)
        rew, rint, l1 = out["reward_ext"][k], out["reward_int"][k], out["transition_error_l1"][k]
        e = 0
        for t in range(T):
            if t in change_set:  # the world changes before step t
                for j in range(R):
                    schedule.apply(P[j], t, change_rngs[j], layout)
                cum, r_sa, v_star0, err = refresh_world()
                err_f = err.reshape(-1)
            a = agent.act(s, agent_u[t], t)  # 1. act
            s_next = (cum[i, s, a] <= env_u[t][:, None]).sum(axis=1)  # 2. the world moves
            if slot:  # ... to the drawn successor slot
                s_next = world.succ[s, s_next]
            r = R_state[i, s_next]  # reward on arrival
            agent.update(s, a, r, s_next, t)  # 3. learn and plan
            rew[:, t] = r
            rint[:, t] = agent.internal_reward
            if measure:  # 4. measure: only the rows `changed_rows` of the learned model changed
                rows = agent.changed_rows
                p_hat_f = agent.learned_model()[0].reshape(R * S * A, S)
                err_f[rows] = np.abs(p_hat_f[rows] - P_f[rows]).sum(axis=1)
                l1[:, t] = err.reshape(R, -1).mean(axis=1)
            if measure and e < len(eval_steps) and t + 1 == eval_steps[e]:
                p_hat, r_hat = agent.learned_model()
                pi_eval, _ = policy_iteration(r_hat, p_hat, eval_gamma, policy0=pi_eval)  # learned MDP
                v_pi = policy_evaluation(r_sa, P, pi_eval, eval_gamma)  # ... evaluated in the true one
                pve[k, :, e] = v_star0 - v_pi[:, start]
                e += 1
            s = s_next  # 5. next state; a new episode every `horizon` steps
            if (t + 1) % horizon == 0:
                s = np.full(R, start, dtype=np.intp)
            if bar is not None and (t + 1) % 100 == 0:
                bar.update(100)
        if bar is not None:
            bar.update(T % 100)
        if keep_agents:
            kept.append((agent, P))
    if bar is not None:
        bar.close()
    meta = {
        "wall_time_s": time.perf_counter() - t0,
        "world_draws": n_draws,
        "worlds": worlds,  # the TabularMDP of each run (experiments.run stores them beside the data)
        "n_states": S,
        "n_actions": A,
        "start": start,
        "horizon": horizon,
    }
    if keep_agents:
        meta["final"] = kept
    return RunResult(
        agents=[n for n, _ in agents],
        reward_ext=out["reward_ext"],
        reward_int=out["reward_int"],
        transition_error_l1=out["transition_error_l1"],
        policy_value_error=pve,
        eval_steps=eval_steps,
        change_steps=np.array(changes, dtype=int),
        runs=run_ids,
        meta=meta,
    )
