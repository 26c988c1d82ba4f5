"""The agent protocol: everything the run loop (`bbn.engine.runner`) may call on an agent.

An agent is built as ``cls(config, n_runs, n_states, n_actions)`` (slot agents:
``cls(config, n_runs, succ, n_actions)``) and works on every run of a batch at once.  Arrays
carry a leading run axis ``R``; per step the run loop passes ``s, a, r, s_next`` as ``(R,)``.

Required (every agent defines them):

- ``n_runs``, ``n_states``, ``n_actions``: the sizes it was built for (`Agent.__init__` sets them);
- ``act(s (R,) int, u (R, n_uniforms) float, t) -> a (R,) int``: the action of each run; `u` are
  uniform draws in [0, 1) from the run's own stream (tie-breaking, exploration);
- ``update(s, a, r, s_next, t) -> None``: learn from one transition per run.

Declared here with a default, so that the run loop asks nothing of an agent that the base
does not answer (it never probes with ``getattr``/``hasattr``):

- ``n_uniforms``: uniform draws per run and step (default ``n_actions``, one per action);
- ``internal_reward``: the last internal reward, ``(R,)`` or a number broadcast over runs
  (default 0.0); ``has_internal_reward`` says whether it means something (default False);
- ``learned_model() -> (p_hat (R,S,A,K), r_hat (R,S,A))`` or None: the agent's learned model,
  for the transition and policy value errors.  None (the default) declares a model-free agent:
  the run loop then records those two measures as NaN, meaning "not defined for this agent"
  (never 0, which would read as a perfect model).  `bbn.agents.base.CountModel` is the
  count model the model-based agents inherit;
- ``changed_rows``: flat pair indices ``(run * S + s) * A + a`` of the rows of the learned
  model that the last `update` changed, or None (the default): any row may have changed, and
  the run loop recomputes the transition error over every pair;
- ``needs_rngs`` (default False): the run loop then calls ``set_rngs(rngs)`` with one
  `numpy.random.Generator` per run (from the run's "agent-draws" stream);
- ``needs_true_model`` (default False): the run loop then calls ``set_true_model(P)`` with the
  runs' initial true transitions ``(R, S, A, S)``;
- ``SCALAR_ONLY``: numeric config fields the agent cannot take per run (default none);
- ``check_config(config)``: a class method that raises ValueError (one line, naming the
  field) when `config` refers to something unknown, such as an unregistered bandit index; the
  registry (`bbn.agents.make_config`) calls it, so a bad value fails before any run.

A base class rather than a `typing.Protocol`: the optional capabilities need defaults the
run loop can rely on, and a Protocol gives its defaults only to classes that subclass it
anyway; an explicit base also makes the registry's check a plain `issubclass`.  `act` and
`update` raise NotImplementedError instead of being abstract methods because the count model
(`bbn.agents.base.CountModel`, an `Agent` so that model-based agents get the protocol with it)
is also built on its own; `bbn.agents.testing.check_agent` checks that an agent defines both.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

__all__ = ["Agent"]


class Agent:
    """Base of every agent: the protocol of the run loop (see the module docstring)."""

    #: Whether ``internal_reward`` means something for this agent.
    has_internal_reward: ClassVar[bool] = False
    #: Whether the run loop must call `set_rngs` (one generator per run).
    needs_rngs: ClassVar[bool] = False
    #: Whether the run loop must call `set_true_model` (the runs' true initial transitions).
    needs_true_model: ClassVar[bool] = False
    #: Numeric config fields this agent takes as one number only (no per-run values).
    SCALAR_ONLY: ClassVar[tuple[str, ...]] = ()
    #: The last internal reward, (R,) or a number broadcast over runs.
    internal_reward: Any = 0.0
    #: Flat pair indices of the learned-model rows the last update changed (None: any row).
    changed_rows: np.ndarray | None = None

    n_runs: int
    n_states: int
    n_actions: int

    def __init__(self, n_runs: int, n_states: int, n_actions: int) -> None:
        self.n_runs, self.n_states, self.n_actions = int(n_runs), int(n_states), int(n_actions)

    @classmethod
    def check_config(cls, config: Any) -> None:
        """Raise ValueError naming the field when `config` refers to something unregistered."""

    @property
    def n_uniforms(self) -> int:
        """Uniform draws per run and step (default: one per action)."""
        return self.n_actions

    def act(self, s: np.ndarray, u: np.ndarray, t: int) -> np.ndarray:
        """The action (R,) of each run in states `s` (R,), from uniforms `u` (R, n_uniforms)."""
        raise NotImplementedError(f"{type(self).__name__} must define act(s, u, t)")

    def update(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray, t: int) -> None:
        """Learn from one transition ``(s, a, r, s_next)`` per run, at step `t`."""
        raise NotImplementedError(f"{type(self).__name__} must define update(s, a, r, s_next, t)")

    def learned_model(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(p_hat, r_hat)``, or None for a model-free agent (its model measures are NaN)."""
        return None

    def set_rngs(self, rngs: list[np.random.Generator]) -> None:
        """One generator per run (called when `needs_rngs`)."""
        raise NotImplementedError(f"{type(self).__name__} declares needs_rngs but does not define set_rngs")

    def set_true_model(self, P: np.ndarray) -> None:
        """The runs' true initial transitions (R, S, A, S) (called when `needs_true_model`)."""
        raise NotImplementedError(f"{type(self).__name__} declares needs_true_model but does not define set_true_model")
