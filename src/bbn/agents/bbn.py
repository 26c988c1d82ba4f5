"""Bellmanian Bandit Network (Bureau & Sebag 2014): eq. (5)-(7), batched over runs.

One bandit per state; the arms are the actions.  For each pair the agent keeps the
external reward (mean arrival reward), the internal reward (the change of the
entropy of the learned next-state distribution, eq. 7) and a Bellman term:

    Q_t(s,a) = cr_i(s,a) + cr_e(s,a) + gamma * sum_s' p(s,a,s') V_t(s'),
    V_t(s')  = max_a' Q_{t-1}(s', a')

and acts by the UCB rule of eq. (5).  `BBNNSAgent` adds the non-stationary
quality and index of eq. (6).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, ClassVar, Literal

import numpy as np

from ..world.kernels import compiled, ulp_noise
from ..world.ties import max_last
from .base import AgentConfig, CountModel, check_choice, check_nonneg, check_open_unit, check_run_lengths, run_values
from .equations import argmax_random, entropy_from_counts, ucb_index

__all__ = [
    "BBNConfig",
    "BBNNSConfig",
    "BBNAgent",
    "BBNNSAgent",
    "INDICES",
    "register_index",
    "resolve_index",
    "READINGS",
]

#: Bandit indices by name: ``f(q (R,A), n_s (R,), n_sa (R,A), C) -> (R,A)``.
#: A new index (e.g. KL-UCB) is one function plus one `register_index` line.
INDICES: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray, float], np.ndarray]] = {"ucb": ucb_index}


def register_index(name: str, fn: Callable[[np.ndarray, np.ndarray, np.ndarray, float], np.ndarray]) -> None:
    """Make `fn` selectable as ``index=name`` in BBN configs."""
    INDICES[name] = fn


def resolve_index(name: str) -> Callable[[np.ndarray, np.ndarray, np.ndarray, float], np.ndarray]:
    """The registered index `name` (ValueError naming `index` otherwise).

    Called when an agent is built or its config checked (`BBNAgent.check_config`), never when
    a config is constructed: a config's validity must not depend on which modules registered
    their indices yet."""
    if name not in INDICES:
        raise ValueError(f"`index` must be one of {', '.join(INDICES)}; got {name!r}")
    return INDICES[name]


@dataclass(frozen=True)
class BBNConfig(AgentConfig):
    """Hyper-parameters of BBN (defaults: the paper's section 5)."""

    gamma: float = 0.95
    C: float = 5.0
    backup: Literal["sync", "converge", "visited"] = "sync"
    internal: Literal["mean", "sum"] = "mean"
    external: Literal["mean", "sum"] = "mean"
    q_untried: float = 0.0
    index: str = "ucb"
    converge_tol: float = 1e-6

    FIELD_DOCS: ClassVar[dict[str, str]] = {
        "gamma": "discount of the Bellman term (paper: 0.95)",
        "C": "UCB exploration weight of eq. 5 (paper: 5.0)",
        "backup": "Bellman backup per step: 'sync' (one sweep over all pairs, V_t = max Q_{t-1} as written), "
        "'converge' (sweep to converge_tol), 'visited' (only the visited pair)",
        "internal": "cr_i: 'mean' of the internal rewards of the pair (default) or their 'sum'",
        "external": "cr_e: 'mean' of the external rewards of the pair (default) or their 'sum' "
        "(internal='sum' with external='sum': both cumulative rewards are sums)",
        "q_untried": "Q of a pair never tried (its UCB index is +inf; this value enters V = max Q)",
        "index": "bandit index: 'ucb' (eq. 5) or a registered one (e.g. 'kl-ucb')",
        "converge_tol": "sup-norm tolerance of backup='converge'",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {
        "gamma": "(0, 1)",
        "C": "[0, inf)",
        "q_untried": "(-inf, inf)",
        "converge_tol": "(0, inf)",
    }

    def validate(self) -> None:
        check_open_unit("gamma", self.gamma)
        check_nonneg("C", self.C)
        check_choice("backup", self.backup, ("sync", "converge", "visited"))
        check_choice("internal", self.internal, ("mean", "sum"))
        check_choice("external", self.external, ("mean", "sum"))
        # `index` is resolved when the agent is built or its config checked (`resolve_index`)
        if not np.all(np.asarray(self.converge_tol) > 0):
            raise ValueError(f"`converge_tol` must be > 0; got {self.converge_tol}")


@dataclass(frozen=True)
class BBNNSConfig(BBNConfig):
    """BBN for non-stationary worlds, eq. (6) (paper: delta = 0.98)."""

    delta: float = 0.98
    reading: Literal["as-written", "recursive", "discounted-ucb"] = "as-written"

    FIELD_DOCS: ClassVar[dict[str, str]] = {
        "delta": "discount per step since the pair's last visit, eq. 6 (paper: 0.98)",
        "reading": "eq. 6 reading: 'as-written' (r_i + r_e of the last visit + delta^dt * Q of eq. 5 at that "
        "visit; counts n * delta^dt), 'recursive' (Q_{t-dt} is Q_ns itself: no Bellman term), "
        "'discounted-ucb' (Garivier & Moulines: discounted means and model plus the Bellman term)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"delta": "(0, 1)"}

    def validate(self) -> None:
        super().validate()
        check_open_unit("delta", self.delta)
        check_choice("reading", self.reading, ("as-written", "recursive", "discounted-ucb"))


class BBNArrays:
    """What BBN keeps in either layout (dense `BBNAgent`, slot `bbn.agents.slots.SparseBBNAgent`):
    the per-pair arrays of eq. 5 and 7, the action choice of eq. 5, the update of eq. 7 and the
    Bellman backup.  Mixed in before the count model (`bbn.agents.base.CountModel`, either
    layout), which provides the counts and the layout's ``expectation`` and ``successor_values``."""

    if TYPE_CHECKING:  # what the count model provides (`bbn.agents.base.CountModel`)
        n_runs: int
        n_slots: int
        n_sa: np.ndarray
        p_hat: np.ndarray
        _runs: np.ndarray
        _n_sas_f: np.ndarray
        _n_sa_f: np.ndarray
        _sum_r_f: np.ndarray
        _r_hat_f: np.ndarray

        def observe(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray) -> np.ndarray: ...
        def expectation(self, model: np.ndarray, V: np.ndarray) -> np.ndarray: ...
        def successor_values(self, V: np.ndarray, f: np.ndarray) -> np.ndarray: ...

    @classmethod
    def check_config(cls, config: BBNConfig) -> None:
        """The bandit index must be registered (`resolve_index`)."""
        resolve_index(config.index)

    def _init_bbn(self, config: BBNConfig, R: int, S: int, A: int) -> None:
        self.config = config
        check_run_lengths(config, R)
        # numeric fields as used: a scalar, or one value per run broadcast over the run axis
        self._C = run_values(config.C, R, 1)  # against (R, A)
        self._gamma = run_values(config.gamma, R, 2)  # against (R, S, A)
        self._gamma_r = run_values(config.gamma, R)  # against (R,)
        self._tol = run_values(config.converge_tol, R)
        q0 = run_values(config.q_untried, R, 2)
        q0 = float(q0) if np.ndim(q0) == 0 else q0
        self.entropy = np.zeros((R, S, A))  # Entropy_t(s, a) of eq. 7
        self.sum_ri = np.zeros((R, S, A))  # sum of internal rewards (telescopes to the entropy)
        self.base = np.full((R, S, A), q0)  # cr_i + cr_e (q_untried if untried)
        self.tried = np.zeros((R, S, A))  # 1.0 once tried: masks the Bellman term
        self.Q = np.full((R, S, A), q0)
        self._index = resolve_index(config.index)
        self._entropy_f = self.entropy.reshape(-1)
        self._sum_ri_f = self.sum_ri.reshape(-1)
        self._base_f = self.base.reshape(-1)
        self._tried_f = self.tried.reshape(-1)

    # -- act: eq. 5 ---------------------------------------------------------------------------
    def act(self, s: np.ndarray, u: np.ndarray, t: int) -> np.ndarray:
        i = self._runs
        n_sa = self.n_sa[i, s]
        index = self._index(self.Q[i, s], n_sa.sum(axis=1), n_sa, self._C)  # eq. 5
        return argmax_random(index, u, self.config.tie_tol)

    # -- update: eq. 7 and the Bellman term ---------------------------------------------------
    def update(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray, t: int) -> None:
        f = self.observe(s, a, r, s_next)
        r_i = self._internal_reward(f)
        self._set_base(f, r_i)
        self._backup(f, self.p_hat)  # the layout's Bellman backup

    def _internal_reward(self, f: np.ndarray) -> np.ndarray:
        """r^(i) of eq. 7 for the visited pairs `f`; the entropy of a distribution does not
        depend on how its support is indexed, so slot counts give the dense value."""
        # eq. 7: Entropy_t(s, a) (`entropy_from_counts`), r^(i) = Entropy_t - Entropy_{t-1}, in one
        # compiled call for every run (numpy's operations in numpy's order)
        r_i = np.empty(self.n_runs)
        noise, pos = ulp_noise()
        compiled().entropy_update(
            self._n_sas_f, np.ascontiguousarray(f, dtype=np.int64), self._entropy_f, r_i, noise, pos
        )
        return r_i

    def _backup(self, f: np.ndarray, model: np.ndarray) -> None:
        """Q = base + gamma * sum_k model V(succ[s, k]), with V = max_a' Q (of the previous step),
        in the count model's layout (`expectation`, `successor_values`)."""
        g = self._gamma
        if self.config.backup == "visited":
            V = self._state_values(self.Q)  # V_t(s') = max_a' Q_{t-1}(s', a')
            pv = np.einsum("rk,rk->r", model.reshape(-1, self.n_slots)[f], self.successor_values(V, f))
            self.Q.reshape(-1)[f] = self._base_f[f] + self._gamma_r * pv
            return
        active = np.ones(self.n_runs, dtype=bool)
        for _ in range(1 if self.config.backup == "sync" else 100_000):
            V = self._state_values(self.Q)  # V_t(s') = max_a' Q_{t-1}(s', a')
            Q_new = self.base + g * self.expectation(model, V) * self.tried
            if self.config.backup == "sync":
                self.Q = Q_new
                return
            # each run stops on its own residual, so a run never depends on its batch
            residual = np.abs(Q_new - self.Q).reshape(self.n_runs, -1).max(axis=1)
            self.Q = np.where(active[:, None, None], Q_new, self.Q)
            active &= residual >= self._tol
            if not active.any():
                return

    @staticmethod
    def _state_values(Q: np.ndarray) -> np.ndarray:
        """``V = max_a Q`` (R, S)."""
        return max_last(Q)

    def _set_base(self, f: np.ndarray, r_i: np.ndarray) -> None:
        """Record the internal reward `r_i` of the visited pairs `f` (flat indices) and set their
        cr_i + cr_e of eq. 5 (means or sums, as configured); the pairs are tried from now on."""
        self.internal_reward = r_i
        self._sum_ri_f[f] += r_i
        cr_i = self._sum_ri_f[f] / self._n_sa_f[f] if self.config.internal == "mean" else self._sum_ri_f[f]
        cr_e = self._r_hat_f[f] if self.config.external == "mean" else self._sum_r_f[f]
        self._base_f[f] = cr_i + cr_e  # eq. 5: cr_i + cr_e
        self._tried_f[f] = 1.0


class BBNAgent(BBNArrays, CountModel):
    """Batched BBN (eq. 5, 7).  See the module docstring."""

    has_internal_reward: ClassVar[bool] = True

    def __init__(self, config: BBNConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(n_runs, n_states, n_actions)
        self._init_bbn(config, n_runs, n_states, n_actions)


class BBNNSAgent(BBNAgent):
    """BBN with the non-stationary quality and index of eq. (6).

    One reading of eq. 6 per `config.reading`, each a small strategy class (`READINGS`) that
    implements `act`, `update` and `learned_model` on the agent's arrays:

    - ``as-written`` (`AsWritten`): at the pair's visit at time t0 store ``r_last = r_i + r_e``
      and the snapshot ``Q_{t0}(s,a)`` of eq. 5's Q; at time t use
      ``Q_ns = r_last + delta^(t-t0) Q_{t0}`` and ``n_ns = n(s,a) delta^(t-t0)``.
    - ``recursive`` (`Recursive`): as above but ``Q_{t0}`` is ``Q_ns`` itself just before the
      visit (a discounted sum of past rewards; no Bellman term).
    - ``discounted-ucb`` (`DiscountedUCB`): Garivier & Moulines' discounted UCB lifted to the
      network: discounted counts, discounted mean rewards and a discounted next-state model, Q
      of eq. 5 built from them, index ``Q + C sqrt(log n_d(s) / n_d(s,a))``.
    """

    # the arrays of the reading in use (set by its constructor)
    r_last: np.ndarray  # AsWritten, Recursive
    q_snap: np.ndarray
    n_disc: np.ndarray  # DiscountedUCB
    p_disc: np.ndarray
    mean_disc: np.ndarray

    def __init__(self, config: BBNNSConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(config, n_runs, n_states, n_actions)
        R = n_runs
        self.t_last = np.zeros((R, n_states, n_actions))  # time of the last visit
        self._delta = run_values(config.delta, R, 1)  # against (R, A)
        self._delta_r = run_values(config.delta, R)  # against (R,)
        self.reading = READINGS[config.reading](self)

    def act(self, s: np.ndarray, u: np.ndarray, t: int) -> np.ndarray:
        return self.reading.act(s, u, t)

    def update(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray, t: int) -> None:
        self.reading.update(s, a, r, s_next, t)

    def learned_model(self) -> tuple[np.ndarray, np.ndarray]:
        return self.reading.learned_model()


class AsWritten:
    """Eq. 6 as written: ``Q_ns = r_last + delta^dt Q_{t0}``, ``n_ns = n(s,a) delta^dt``, with
    ``Q_{t0}`` the Q of eq. 5 just after the pair's last visit; the learned model is eq. 5's."""

    def __init__(self, agent: BBNNSAgent) -> None:
        self.agent = agent
        shape = agent.Q.shape
        agent.r_last = np.zeros(shape)  # r_i + r_e at the last visit
        agent.q_snap = np.zeros(shape)  # Q_{t - dt}

    def act(self, s: np.ndarray, u: np.ndarray, t: int) -> np.ndarray:
        ag = self.agent
        i = ag._runs
        w = np.power(ag._delta, t - ag.t_last[i, s])  # delta^dt, eq. 6
        q_ns = ag.r_last[i, s] + ag.q_snap[i, s] * w  # Q_{t,ns} of eq. 6
        n_ns = ag.n_sa[i, s] * w  # n_{t,ns}(s,a) = n_t(s,a) delta^dt
        index = ag._index(q_ns, ag.n_sa[i, s].sum(axis=1), n_ns, ag._C)  # eq. 6
        return argmax_random(index, u, ag.config.tie_tol)

    def update(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray, t: int) -> None:
        ag = self.agent
        f = ag.pair_index(s, a)
        self._before_visit(f, t)
        BBNArrays.update(ag, s, a, r, s_next, t)  # eq. 5 and 7
        ag.r_last.reshape(-1)[f] = ag.internal_reward + r
        self._after_visit(f)
        ag.t_last.reshape(-1)[f] = t

    def _before_visit(self, f: np.ndarray, t: int) -> None:
        """Nothing before the visit as written."""

    def _after_visit(self, f: np.ndarray) -> None:
        self.agent.q_snap.reshape(-1)[f] = self.agent.Q.reshape(-1)[f]  # Q_{t0}(s,a) of eq. 5

    def learned_model(self) -> tuple[np.ndarray, np.ndarray]:
        return self.agent.p_hat, self.agent.r_hat


class Recursive(AsWritten):
    """Eq. 6 read recursively: ``Q_{t0}`` is ``Q_ns`` itself just before the visit."""

    def _before_visit(self, f: np.ndarray, t: int) -> None:
        ag = self.agent
        w = np.power(ag._delta_r, t - ag.t_last.reshape(-1)[f])
        ag.q_snap.reshape(-1)[f] = ag.r_last.reshape(-1)[f] + ag.q_snap.reshape(-1)[f] * w

    def _after_visit(self, f: np.ndarray) -> None:
        """``Q_ns`` already became ``Q_{t0}`` before the visit."""


class DiscountedUCB:
    """Discounted UCB (Garivier & Moulines) on the network: every statistic of a pair decays by
    ``delta^dt`` before its new sample; the learned model is the discounted one."""

    def __init__(self, agent: BBNNSAgent) -> None:
        self.agent = agent
        R, S, A = agent.Q.shape
        agent.n_disc = np.zeros((R, S, A))  # discounted count as of the last visit
        agent.p_disc = np.full((R, S, A, S), 1.0 / S)  # discounted next-state model
        agent.mean_disc = np.zeros((R, S, A))  # discounted mean of r_i + r_e

    def act(self, s: np.ndarray, u: np.ndarray, t: int) -> np.ndarray:
        ag = self.agent
        i = ag._runs
        w = np.power(ag._delta, t - ag.t_last[i, s])  # delta^dt
        n_d = ag.n_disc[i, s] * w
        index = ag._index(ag.Q[i, s], n_d.sum(axis=1), n_d, ag._C)
        return argmax_random(index, u, ag.config.tie_tol)

    def update(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray, t: int) -> None:
        ag = self.agent
        f = ag.observe(s, a, r, s_next)
        R, S, A = ag.n_runs, ag.n_states, ag.n_actions
        w = np.power(ag._delta_r, t - ag.t_last.reshape(-1)[f])
        n_old = ag.n_disc.reshape(-1)[f] * w
        n_new = n_old + 1.0
        p_f = ag.p_disc.reshape(R * S * A, S)
        p_old = p_f[f]
        p_new = p_old * (n_old / n_new)[:, None]
        p_new[ag._runs, s_next] += 1.0 / n_new
        h_old = np.where(n_old > 0, entropy_from_counts(p_old), 0.0)
        r_i = entropy_from_counts(p_new) - h_old  # eq. 7 on the discounted model
        p_f[f] = p_new
        m_f = ag.mean_disc.reshape(-1)
        m_f[f] = (m_f[f] * n_old + r_i + r) / n_new
        ag.n_disc.reshape(-1)[f] = n_new
        ag.t_last.reshape(-1)[f] = t
        ag.internal_reward = r_i
        ag._base_f[f] = m_f[f]
        ag._tried_f[f] = 1.0
        ag.changed_rows = f
        ag._backup(f, ag.p_disc)

    def learned_model(self) -> tuple[np.ndarray, np.ndarray]:
        return self.agent.p_disc, self.agent.r_hat


#: The readings of eq. 6 (``BBNNSConfig.reading``) -> their strategy class.
READINGS: dict[str, type] = {"as-written": AsWritten, "recursive": Recursive, "discounted-ucb": DiscountedUCB}
