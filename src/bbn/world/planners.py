"""Exact planners, batched over runs: those of the model-based agents (`bbn.agents.planning`), of
the policy value error measure, and of `bbn.world.mdp` (value and policy iteration of a world).

`PolicyIteration` is Howard's policy iteration, warm-started from the previous policy and
incremental between calls.  Each run keeps its last evaluated system ``I - gamma P_pi`` (its bits,
its value, and its LU factors or its inverse): an unchanged system reuses its value; a system
whose rows changed in a few places (a step changes one pair of each run, a policy switch one row
per state) is updated by Sherman-Morrison rank-one updates of the inverse, in O(S^2) instead of a
new O(S^3) solve; a system changed in more than 8 rows, or after 32 updates, is factored afresh.
`PolicyIteration.evaluate` evaluates a given policy through the same cache (the policy value
error's learned policies in the true worlds).  `value_iteration` is warm-started value iteration.
All run in the compiled kernels of `bbn.world.compiled`, one run after the other; they make the
decisions of `bbn.world.mdp.policy_iteration` (the same tie rule, `bbn.world.ties`, with the same
tolerance formulas), and their values agree with numpy's linear algebra to about 1e-13 relative
(``tests/agents/test_planner_equivalence.py``), far inside the tie rule's 1e-9.

``gamma`` (and ``tol``) may be a float or an array of shape (R,), one value per run.
"""

from __future__ import annotations

import numpy as np

from . import kernels as _kernels
from .ties import TIE_TOL

__all__ = [
    "PolicyIteration",
    "policy_evaluation",
    "value_iteration",
    "kernels",
    "compile_seconds",
]


#: The compiled kernels (`bbn.world.compiled`), loaded on first use; `compile_seconds` is how long that took.
kernels = _kernels.compiled
compile_seconds = _kernels.compile_seconds


#: Evaluations after which a run's policy iteration is declared stuck (as `bbn.world.mdp.policy_iteration`).
MAX_ITER = 1000


def _per_run(value: float | np.ndarray, n_runs: int, name: str = "gamma") -> np.ndarray:
    """(R,) float64 values of a scalar or of one value per run (an (R,) array or sequence)."""
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        return np.full(n_runs, float(v))
    if v.shape != (n_runs,):
        raise ValueError(f"`{name}` must be a number or one value per run ({n_runs},); got shape {v.shape}")
    return np.ascontiguousarray(v)


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


class PolicyIteration:
    """Policy iteration of R runs' planning models ``P (R*S*A, S)``, ``r (R, S, A)``.

    Each evaluation solves ``(I - gamma P_pi) V = r_pi`` (LU with partial pivoting), then
    ``Q = r + gamma P V``; a state switches where the best action is better than the current one
    by more than ``max(tie_tol, 1e-12) * (1 + |Q|)`` (no cycling between ties), to the lowest action
    index tied with the best (`bbn.world.ties.argmax_first`), so that rounding in the last bits
    chooses nothing; a run stops when no state switches.  ``evaluations`` counts the batched
    evaluations (the most any run needed, per call), ``solves`` the per-run linear solves made."""

    def __init__(self, n_runs: int, n_states: int, n_actions: int) -> None:
        R, S, A = n_runs, n_states, n_actions
        self.shape = (R, S, A)
        self._kernel = kernels().policy_iteration
        # the last solved system of each run (bits of P_pi and r_pi, its gamma and value)
        self._cP = np.zeros((R, S, S), dtype=np.int64)
        self._cr = np.zeros((R, S), dtype=np.int64)
        self._cV = np.zeros((R, S))
        self._cg = np.zeros(R)
        self._valid = np.zeros(R, dtype=bool)
        self._cInv = np.zeros((R, S, S))  # the LU factors, or the inverse, of I - gamma P_pi of the cached system
        self._cperm = np.zeros((R, S), dtype=np.int64)  # the factors' row order
        self._cn = np.zeros(R, dtype=np.int64)  # -1: factors; else rank-one updates made to the inverse
        self._stats = np.zeros(3, dtype=np.int64)  # evaluations, solves, rank-one updates
        self.max_iter = MAX_ITER  # evaluations after which a run is declared stuck

    @property
    def evaluations(self) -> int:
        return int(self._stats[0])

    @property
    def solves(self) -> int:
        """Systems factored afresh (LU with partial pivoting)."""
        return int(self._stats[1])

    @property
    def values(self) -> np.ndarray:
        """V (R, S): each run's value of the policy of its last evaluation (after `plan`: of the
        policy it returned)."""
        return self._cV.copy()

    @property
    def updates(self) -> int:
        """Rank-one (Sherman-Morrison) updates of an inverse."""
        return int(self._stats[2])

    def plan(
        self, P_f: np.ndarray, r: np.ndarray, policy: np.ndarray, gamma: float | np.ndarray, tie_tol: float = TIE_TOL
    ) -> tuple[np.ndarray, np.ndarray]:
        """(policy (R, S), Q (R, S, A)) of the optimal policies, starting from `policy`.

        `P_f` is the (R*S*A, S) planning model, `r` the (R, S, A) planning reward, `gamma` a
        float or one discount per run (R,), `tie_tol` the tie rule's tolerance."""
        pi = np.array(policy, dtype=np.int64)  # a copy, C-contiguous
        Q = np.empty(self.shape)
        self._run(P_f, r, pi, gamma, tie_tol, Q, improve=True)
        return pi.astype(np.intp, copy=False), Q

    def evaluate(self, P_f: np.ndarray, r: np.ndarray, policy: np.ndarray, gamma: float | np.ndarray) -> np.ndarray:
        """V (R, S): the exact value of each run's `policy` (R, S) on ``P_f (R*S*A, S)``, ``r (R, S, A)``,
        with the same cache (a policy that changed in a few states is a few rank-one updates)."""
        pi = np.array(policy, dtype=np.int64)
        self._run(P_f, r, pi, gamma, TIE_TOL, np.empty(self.shape), improve=False)
        return self._cV.copy()

    def _run(
        self,
        P_f: np.ndarray,
        r: np.ndarray,
        pi: np.ndarray,
        gamma: float | np.ndarray,
        tie_tol: float,
        Q: np.ndarray,
        *,
        improve: bool,
    ) -> None:
        R, S, A = self.shape
        P3, r3 = _f64(P_f).reshape(R, S * A, S), _f64(r)
        noise, pos = _kernels.ulp_noise()
        status = self._kernel(
            P3,
            P3.view(np.int64),
            r3,
            r3.view(np.int64),
            pi,
            _per_run(gamma, R),
            float(tie_tol),
            Q,
            self._cP,
            self._cP.view(np.float64),
            self._cr,
            self._cV,
            self._cg,
            self._valid,
            self._cInv,
            self._cperm,
            self._cn,
            noise,
            pos,
            self.max_iter,
            self._stats,
            improve,
        )
        if status == kernels().SINGULAR:
            raise np.linalg.LinAlgError("Singular matrix")
        if status == kernels().NO_CONVERGENCE:
            raise RuntimeError(f"policy iteration did not stabilise in {self.max_iter} evaluations (`max_iter`)")


def policy_evaluation(P: np.ndarray, r: np.ndarray, policy: np.ndarray, gamma: float | np.ndarray) -> np.ndarray:
    """V (R, S): the exact value of each run's deterministic `policy` (R, S) on ``P (R, S, A, S)``,
    ``r (R, S, A)``: ``(I - gamma P_pi) V = r_pi`` solved by LU with partial pivoting (the compiled
    twin of `bbn.world.mdp.policy_evaluation`; values agree to the last few bits)."""
    R, S, A = r.shape
    V = np.empty((R, S))
    noise, pos = _kernels.ulp_noise()
    status = kernels().policy_evaluation(
        _f64(P).reshape(R, S * A, S),
        _f64(r),
        np.ascontiguousarray(policy, dtype=np.int64),
        _per_run(gamma, R),
        V,
        noise,
        pos,
    )
    if status == kernels().SINGULAR:
        raise np.linalg.LinAlgError("Singular matrix")
    return V


def value_iteration(
    P: np.ndarray, r: np.ndarray, Q: np.ndarray, gamma: float | np.ndarray, tol: float | np.ndarray
) -> tuple[np.ndarray, int]:
    """(Q, sweeps): value iteration on ``P (R, S*A, S)``, ``r (R, S, A)``, warm-started from `Q`.

    ``Q <- r + gamma P max_a Q`` for every run until the run's sup-norm change is below
    `tol`; a run that stopped keeps its Q while the others go on.  `sweeps` is the number of
    sweeps of the slowest run (the batched passes)."""
    R, S, A = Q.shape
    Q = np.array(Q, dtype=np.float64)  # a copy, updated in place
    noise, pos = _kernels.ulp_noise()
    sweeps = kernels().value_iteration(
        _f64(P).reshape(R, S * A, S),
        _f64(r),
        Q,
        _per_run(gamma, R),
        _per_run(tol, R, "vi_tol"),
        noise,
        pos,
        np.empty((S, A)),
    )
    return Q, int(sweeps)
