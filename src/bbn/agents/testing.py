"""Conformance checks of an agent against the protocol (`bbn.agents.protocol.Agent`).

`check_agent` runs an agent on a tiny random world with a loop of its own, written against
the protocol only (the run loop of `bbn.engine.runner` is one layer up), and raises
AssertionError with a message naming the agent and what failed:

- the class subclasses `Agent` and defines ``act`` and ``update``; its config passes
  ``check_config``;
- shapes and dtypes at every step: ``act`` returns ``(R,)`` integers in ``[0, A)``, ``update``
  returns None, ``n_uniforms`` is a positive integer, ``internal_reward`` is finite and
  broadcasts to ``(R,)``; the learned model (when not None) is ``p_hat (R,S,A,S)``,
  ``r_hat (R,S,A)``, finite, its rows sum to 1, and only the rows ``changed_rows`` (when not
  None: flat pair indices) differ after an update;
- determinism: the same seed gives the same actions, rewards, internal rewards and model;
- batch independence: run ``i`` of a batch equals run ``i`` computed alone;
- per-run fields: a batch whose numeric fields hold one value per run (except the agent's
  ``SCALAR_ONLY`` and the config's ``SCALAR_FIELDS``) equals each run alone with its values.

>>> check_agent("bbn")  # silent when the agent conforms
"""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence, cast

import numpy as np

from . import REGISTRY, AgentSpec
from .base import AgentConfig, field_hints, numeric_kind, per_run_fields
from .protocol import Agent

__all__ = ["check_agent", "tiny_world"]

#: Steps after which an episode restarts at state 0 in `check_agent`'s loop.
_HORIZON = 25


def tiny_world(seed: int = 0, n_states: int = 6, n_actions: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """``(P (S, A, S), R (S,))``: a random world whose rows have full support and rewards in {-1, 0, 1}."""
    rng = np.random.default_rng([seed, 7])
    P = rng.dirichlet(np.full(n_states, 0.5), size=(n_states, n_actions))
    return P, rng.integers(-1, 2, n_states).astype(float)


def check_agent(
    agent: Any,
    config: AgentConfig | None = None,
    *,
    n_runs: int = 3,
    n_states: int = 6,
    n_actions: int = 3,
    n_steps: int = 150,
    seed: int = 0,
) -> None:
    """Check agent `agent` against the protocol; AssertionError naming what failed.

    Parameters
    ----------
    agent : a registered name (`bbn.agents.REGISTRY`) or an `bbn.agents.AgentSpec`.
    config : the config to check (default: the spec's defaults).
    n_runs, n_states, n_actions, n_steps : the size of the batch, of the world and of the run.
    seed : the seed of the world and of every draw.
    """
    name, spec = _resolve(agent)
    cls = spec.agent_cls
    where = f"check_agent({name})"
    _require(isinstance(cls, type) and issubclass(cls, Agent), where, f"{cls!r} must subclass bbn.agents.Agent")
    for method in ("act", "update"):
        _require(getattr(cls, method) is not getattr(Agent, method), where, f"{cls.__name__} must define {method}")
    cfg = spec.config() if config is None else config
    cls.check_config(cfg)
    world = tiny_world(seed, n_states, n_actions)
    runs = list(range(n_runs))
    trace = _trace(cls, cfg, world, runs, n_steps, seed, where)
    _require(np.isfinite(trace["reward_int"]).all(), where, "internal_reward must be finite")
    _same(trace, _trace(cls, cfg, world, runs, n_steps, seed, where), where, "two runs with the same seed")
    per_run = per_run_fields(cfg)  # a config with per-run values: run i alone takes its own
    for i in sorted({0, n_runs - 1}):
        alone_cfg = dataclasses.replace(cfg, **{k: v[i] for k, v in per_run.items()}) if per_run else cfg
        alone = _trace(cls, alone_cfg, world, [i], n_steps, seed, where)
        _same({k: v[i : i + 1] for k, v in trace.items()}, alone, where, f"run {i} of the batch and run {i} alone")
    _check_per_run(spec, cfg, world, n_steps, seed, where)


def _resolve(agent: Any) -> tuple[str, Any]:
    if isinstance(agent, AgentSpec):
        return agent.agent_cls.__name__, agent
    if agent not in REGISTRY:
        raise ValueError(f"`agent` must be a registered name or an AgentSpec; got {agent!r}")
    return str(agent), REGISTRY[agent]


def _require(ok: Any, where: str, message: str) -> None:
    if not ok:
        raise AssertionError(f"{where}: {message}")


def _same(a: dict[str, np.ndarray], b: dict[str, np.ndarray], where: str, what: str) -> None:
    for key in a:
        x, y = a[key], b[key]
        _require(x.shape == y.shape, where, f"`{key}` has shape {x.shape} and {y.shape} in {what}")
        differs = ~((x == y) | (np.isnan(x) & np.isnan(y)))
        if differs.any():
            step = int(np.argwhere(differs)[0][1])
            raise AssertionError(f"{where}: `{key}` differs between {what} (first at step {step})")


def _trace(
    cls: type,
    cfg: AgentConfig,
    world: tuple[np.ndarray, np.ndarray],
    runs: Sequence[int],
    T: int,
    seed: int,
    where: str,
) -> dict[str, np.ndarray]:
    """Run `cls` on `world` for the run indices `runs` (each run's draws keyed by its index) and
    check the protocol at every step; returns per-run, per-step arrays (run axis first)."""
    P, state_rewards = world
    S, A = state_rewards.size, P.shape[1]
    R = len(runs)
    agent = cls(cfg, R, S, A)
    _require(
        (agent.n_runs, agent.n_states, agent.n_actions) == (R, S, A),
        where,
        f"n_runs, n_states, n_actions must be {(R, S, A)}; got {(agent.n_runs, agent.n_states, agent.n_actions)}",
    )
    if agent.needs_rngs:
        agent.set_rngs([np.random.default_rng([seed, 1, r]) for r in runs])
    if agent.needs_true_model:
        agent.set_true_model(np.broadcast_to(P, (R, S, A, S)).copy())
    n_u = agent.n_uniforms
    _require(isinstance(n_u, (int, np.integer)) and n_u >= 1, where, f"n_uniforms must be a positive int; got {n_u!r}")
    u = np.stack([np.random.default_rng([seed, 2, r]).random((T, n_u)) for r in runs], axis=1)
    e = np.stack([np.random.default_rng([seed, 3, r]).random(T) for r in runs], axis=1)
    cum = np.cumsum(P, axis=-1)
    model = _model(agent, R, S, A, where)
    out = {k: np.zeros((R, T)) for k in ("action", "reward", "reward_int", "l1")}
    out["r_hat"] = np.zeros((R, T, S * A))
    s = np.zeros(R, dtype=np.intp)
    for t in range(T):
        a = agent.act(s.copy(), u[t], t)
        _require(
            isinstance(a, np.ndarray)
            and a.shape == (R,)
            and np.issubdtype(a.dtype, np.integer)
            and ((a >= 0) & (a < A)).all(),
            where,
            f"act must return an (R,) integer array in [0, {A}); got {_describe(a)} at step {t}",
        )
        s_next = np.minimum((cum[s, a] <= e[t][:, None]).sum(axis=1), S - 1)
        r = state_rewards[s_next]
        _require(agent.update(s.copy(), a, r, s_next, t) is None, where, "update must return None")
        ir = np.asarray(agent.internal_reward, dtype=float)
        _require(ir.ndim == 0 or ir.shape == (R,), where, f"internal_reward must be a number or (R,); got {ir.shape}")
        out["action"][:, t], out["reward"][:, t], out["reward_int"][:, t] = a, r, ir
        new = _model(agent, R, S, A, where)
        if model is None or new is None:
            _require(model is None and new is None, where, "learned_model must be None at every step or never")
            out["l1"][:, t], out["r_hat"][:, t] = np.nan, np.nan
        else:
            _check_changed_rows(agent.changed_rows, model, new, R * S * A, where, t)
            out["l1"][:, t] = np.abs(new[0] - P).sum(axis=-1).mean(axis=(1, 2))
            out["r_hat"][:, t] = new[1].reshape(R, -1)
        model = new
        s = s_next if (t + 1) % _HORIZON else np.zeros(R, dtype=np.intp)
    return out


def _model(agent: Agent, R: int, S: int, A: int, where: str) -> tuple[np.ndarray, np.ndarray] | None:
    """A copy of the agent's learned model after checking it (None for a model-free agent)."""
    model = agent.learned_model()
    if model is None:
        return None
    _require(isinstance(model, tuple) and len(model) == 2, where, "learned_model must return (p_hat, r_hat) or None")
    p_hat, r_hat = (np.array(x, dtype=float) for x in model)
    _require(
        p_hat.shape == (R, S, A, S) and r_hat.shape == (R, S, A),
        where,
        f"learned_model must be p_hat {(R, S, A, S)} and r_hat {(R, S, A)}; got {p_hat.shape}, {r_hat.shape}",
    )
    _require(np.isfinite(p_hat).all() and np.isfinite(r_hat).all(), where, "learned_model must be finite")
    _require(np.allclose(p_hat.sum(axis=-1), 1.0, rtol=0, atol=1e-9), where, "the rows of p_hat must sum to 1")
    return p_hat, r_hat


def _check_changed_rows(
    rows: Any, old: tuple[np.ndarray, np.ndarray], new: tuple[np.ndarray, np.ndarray], n_rows: int, where: str, t: int
) -> None:
    """Only the rows `rows` (flat pair indices; None: any) of the learned model changed."""
    if rows is None:
        return
    rows = np.asarray(rows)
    _require(
        rows.ndim == 1 and np.issubdtype(rows.dtype, np.integer) and ((rows >= 0) & (rows < n_rows)).all(),
        where,
        f"changed_rows must be None or 1-D flat pair indices in [0, {n_rows}); got {_describe(rows)}",
    )
    kept = np.ones(n_rows, dtype=bool)
    kept[rows] = False
    for k, (x, y) in enumerate(zip(old, new)):
        x, y = x.reshape(n_rows, -1), y.reshape(n_rows, -1)
        _require(
            np.array_equal(x[kept], y[kept]),
            where,
            f"{('p_hat', 'r_hat')[k]} changed outside changed_rows at step {t} (the transition error "
            "is updated on those rows only)",
        )


def _describe(x: Any) -> str:
    return f"shape {x.shape}, dtype {x.dtype}" if isinstance(x, np.ndarray) else repr(type(x).__name__)


def _check_per_run(
    spec: Any, cfg: AgentConfig, world: tuple[np.ndarray, np.ndarray], T: int, seed: int, where: str
) -> None:
    """A batch of runs [0, 1, 0] whose per-run-capable fields hold three values equals each run alone."""
    values = _per_run_values(spec, cfg)
    if not values:
        return
    runs = [0, 1, 0]
    try:
        batch_cfg = dataclasses.replace(cfg, **cast(dict[str, Any], values))  # fields of any type
    except ValueError:  # cross-field checks: one field at a time
        for key, vals in values.items():
            _compare_per_run(spec, cfg, {key: vals}, world, runs, T, seed, where)
        return
    _compare_per_run(spec, cfg, values, world, runs, T, seed, where, batch_cfg)


def _compare_per_run(
    spec: Any,
    cfg: AgentConfig,
    values: dict[str, tuple],
    world: tuple[np.ndarray, np.ndarray],
    runs: list[int],
    T: int,
    seed: int,
    where: str,
    batch_cfg: AgentConfig | None = None,
) -> None:
    batch_cfg = dataclasses.replace(cfg, **cast(dict[str, Any], values)) if batch_cfg is None else batch_cfg
    batch = _trace(spec.agent_cls, batch_cfg, world, runs, T, seed, where)
    for j, r in enumerate(runs):
        alone_cfg = dataclasses.replace(cfg, **{k: v[j] for k, v in values.items()})
        alone = _trace(spec.agent_cls, alone_cfg, world, [r], T, seed, where)
        _same(
            {k: v[j : j + 1] for k, v in batch.items()},
            alone,
            where,
            f"run {j} of a batch with per-run {', '.join(values)} and that run alone",
        )


def _per_run_values(spec: Any, cfg: AgentConfig) -> dict[str, tuple]:
    """Three valid values (the config's first) of every numeric field the agent takes per run."""
    hints, _ = field_hints(cast(type, type(cfg)))  # cast: mypy takes a dataclass for unhashable
    skip = set(spec.agent_cls.SCALAR_ONLY) | set(cfg.SCALAR_FIELDS)
    out = {}
    for f in dataclasses.fields(cfg):
        kind, d = numeric_kind(hints.get(f.name)), getattr(cfg, f.name)
        if kind is None or f.name in skip or d is None or isinstance(d, tuple):
            continue
        vals = (d, max(1, d // 2), d + 3) if kind is int else ((d, 0.9 * d, 0.97 * d) if d else (d, 0.1, 0.2))
        try:
            for v in vals:
                dataclasses.replace(cfg, **{f.name: v})
        except ValueError:
            continue
        out[f.name] = tuple(vals)
    return out
