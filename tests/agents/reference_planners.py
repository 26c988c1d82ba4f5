"""The numpy planners, kept only as the tested reference of the compiled ones (`bbn.agents.planners`).

The same algorithms, batched over runs with numpy's linear algebra (`bbn.world.kernels`, LAPACK's
solve and BLAS products): `PolicyIteration` is Howard's policy iteration warm-started from the
previous policy, reusing a run's value when its evaluated system is bit-for-bit unchanged;
`value_iteration` is warm-started value iteration.  ``tests/agents/test_planner_equivalence.py``
runs every planning agent with these in place of the compiled planners and requires the same
trajectories.
"""

from __future__ import annotations

import numpy as np

from bbn.world import kernels
from bbn.world.ties import TIE_TOL, argmax_first

__all__ = ["PolicyIteration", "value_iteration"]


def _per_run(value: float | np.ndarray, n_runs: int, name: str = "gamma") -> float | np.ndarray:
    """A scalar as a float; one value per run (an (R,) array or sequence) as an (R, 1, 1)
    column that broadcasts over (R, S, ...) (subset it with ``[rows]``)."""
    if isinstance(value, float):  # np.float64 included
        return value
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        return float(v)
    if v.shape != (n_runs,):
        raise ValueError(f"`{name}` must be a number or one value per run ({n_runs},); got shape {v.shape}")
    return v[:, None, None]


class PolicyIteration:
    """Policy iteration of R runs' planning models ``P (R*S*A, S)``, ``r (R, S, A)``.

    Each evaluation solves ``(I - gamma P_pi) V = r_pi`` (one solve per run), then
    ``Q = r + gamma P V``; a state switches where the best action is better than the current
    one by more than ``max(tie_tol, 1e-12) * (1 + |Q|)`` (no cycling between ties), to the
    lowest action index tied with the best (`bbn.world.ties.argmax_first`), so that rounding
    in the last bits chooses nothing; a run stops when no state switches.  ``evaluations`` counts the
    batched evaluations (loop passes),
    ``solves`` the per-run linear solves actually made."""

    def __init__(self, n_runs: int, n_states: int, n_actions: int) -> None:
        R, S, A = n_runs, n_states, n_actions
        self.shape = (R, S, A)
        self._base = (np.arange(R)[:, None] * S + np.arange(S)) * A  # flat index of (run, s, a=0)
        self._eye = np.eye(S)
        self._system = np.empty((R, S, S))  # buffer of I - gamma P_pi
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None  # P_pi, r_pi, V, gamma
        self.evaluations = 0
        self.solves = 0

    def _evaluate(self, P_pi: np.ndarray, r_pi: np.ndarray, g: float | np.ndarray) -> np.ndarray:
        self.solves += len(P_pi)
        M = np.multiply(P_pi, g, out=self._system[: len(P_pi)])
        return kernels.solve(np.subtract(self._eye, M, out=M), r_pi[:, :, None])  # (I - g P_pi) V = r_pi

    def _first_values(self, P_pi: np.ndarray, r_pi: np.ndarray, g: float | np.ndarray) -> np.ndarray:
        """(R, S, 1) values of the warm-start policies: the previous call's where its system is unchanged."""
        R = self.shape[0]
        g_key = g if isinstance(g, float) else g.reshape(R).copy()  # a copy: the caller may change its array
        c = self._cache
        if c is None:
            need = np.ones(R, dtype=bool)
        else:  # bit patterns, not values: -0.0 and 0.0 differ, as they may in the solve
            need = (
                (P_pi.view(np.int64) != c[0].view(np.int64)).reshape(R, -1).any(axis=1)
                | (r_pi.view(np.int64) != c[1].view(np.int64)).any(axis=1)
                | (g_key != c[3])
            )
        if need.all():
            V = self._evaluate(P_pi, r_pi, g)
        else:
            V = c[2].copy()
            if need.any():
                rows = np.flatnonzero(need)
                V[rows] = self._evaluate(P_pi[rows], r_pi[rows], g if isinstance(g, float) else g[rows])
        self._cache = (P_pi, r_pi, V, g_key)
        return V

    def _improve(
        self, Q_a: np.ndarray, pi: np.ndarray, rows: slice | np.ndarray, n: int, tie_tol: float
    ) -> np.ndarray | None:
        """Switch the policies ``pi[rows]`` of `n` runs (whose Q is `Q_a`) to better actions;
        returns which of them switched (None: none)."""
        p_a, base, Q_f = pi[rows], self._base[:n], Q_a.reshape(-1)
        q_pi, q_best = Q_f.take(base + p_a), Q_f.take(base + Q_a.argmax(axis=2))  # q_best = Q_a.max(axis=2), faster
        if not (q_best > q_pi).any():  # better below implies q_best > q_pi: the usual last evaluation ends here
            return None
        better = q_best > q_pi + max(tie_tol, 1e-12) * (1.0 + np.abs(q_pi))
        improve = better.any(axis=1)
        if improve.any():
            pi[rows] = np.where(better, argmax_first(Q_a, tie_tol), p_a)
        return improve

    def plan(
        self, P_f: np.ndarray, r: np.ndarray, policy: np.ndarray, gamma: float | np.ndarray, tie_tol: float = TIE_TOL
    ) -> tuple[np.ndarray, np.ndarray]:
        """(policy (R, S), Q (R, S, A)) of the optimal policies, starting from `policy`.

        `P_f` is the (R*S*A, S) planning model, `r` the (R, S, A) planning reward, `gamma` a
        float or one discount per run (R,), `tie_tol` the tie rule's tolerance."""
        R, S, A = self.shape
        model = (P_f, P_f.reshape(R, S * A, S), r, r.reshape(-1), _per_run(gamma, R))
        pi = policy.copy()
        idx = self._base + pi  # flat pairs (run, s, pi(s))
        V = self._first_values(P_f.take(idx, axis=0), model[3].take(idx), model[4])
        self.evaluations += 1
        Q = r + model[4] * kernels.matvec(model[1], V).reshape(R, S, A)
        improve = self._improve(Q, pi, slice(None), R, tie_tol)
        if improve is not None and improve.any():
            active = np.flatnonzero(improve)  # runs whose policy may still improve
            self._iterate(model, pi, Q, active, tie_tol)
        return pi, Q

    def _iterate(self, model: tuple, pi: np.ndarray, Q: np.ndarray, active: np.ndarray, tie_tol: float) -> None:
        """The evaluations after the first, of the runs `active` whose policy improved (in place)."""
        (P_f, Pf, r, r_f, g), (_, S, A) = model, self.shape
        V_c, changed = self._cache[2], active
        while active.size:
            self.evaluations += 1
            n = active.size
            lo = int(active[0])
            rows = slice(lo, lo + n) if int(active[-1]) - lo == n - 1 else active  # contiguous: views, no copies
            idx = self._base[rows] + pi[rows]
            g_a = g if isinstance(g, float) else g[rows]
            V = self._evaluate(P_f.take(idx, axis=0), r_f.take(idx), g_a)
            V_c[rows] = V  # each run's last evaluation, for the next call
            Q_a = r[rows] + g_a * kernels.matvec(Pf[rows], V).reshape(n, S, A)
            Q[rows] = Q_a
            improve = self._improve(Q_a, pi, rows, n, tie_tol)
            active = active[improve] if improve is not None else active[:0]
        idx = self._base[changed] + pi[changed]  # the systems of the final policies, for the next call
        self._cache[0][changed], self._cache[1][changed] = P_f.take(idx, axis=0), r_f.take(idx)


def value_iteration(
    P: np.ndarray, r: np.ndarray, Q: np.ndarray, gamma: float | np.ndarray, tol: float | np.ndarray
) -> tuple[np.ndarray, int]:
    """(Q, sweeps): value iteration on ``P (R, S*A, S)``, ``r (R, S, A)``, warm-started from `Q`.

    ``Q <- r + gamma P max_a Q`` for every run until the run's sup-norm change is below
    `tol`; a run that stopped keeps its Q while the others go on."""
    R, S, A = Q.shape
    g, tol = _per_run(gamma, R), _per_run(tol, R, "vi_tol")
    tol = tol if isinstance(tol, float) else tol[:, 0, 0]
    base = (np.arange(R)[:, None] * S + np.arange(S)) * A  # flat index of (run, s, a=0)
    active = np.ones(R, dtype=bool)
    sweeps = 0
    while True:
        sweeps += 1
        V = Q.reshape(-1).take(base + Q.argmax(axis=2))  # = Q.max(axis=2), faster
        Q_new = r + g * kernels.matvec(P, V[:, :, None]).reshape(R, S, A)
        residual = np.abs(Q_new - Q).reshape(R, -1).max(axis=1)
        Q = np.where(active[:, None, None], Q_new, Q)
        active &= residual >= tol
        if not active.any():
            return Q, sweeps
