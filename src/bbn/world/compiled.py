"""Compiled kernels: the planners' policy iteration, policy evaluation and value iteration
(`bbn.agents.planners`), one run after the other inside one compiled call.

The planning agents re-plan after every step on 25-state models; in numpy each evaluation was a
dozen array calls whose overhead outweighed the arithmetic.  Here each run is planned by plain
loops compiled by numba (no ``fastmath``: every sum is done in the order written, no FMA
contraction, so the results are the textbook formulas rounded step by step; they differ from
LAPACK's and BLAS's in the last bits only, which the tie rule of `bbn.world.ties` makes harmless).
The numpy implementation is kept only as the tested reference (``tests/agents/reference_planners.py``):
without numba the planners do not run, they raise one `ImportError` naming the fix.

Compiled code is cached (``cache=True``) in ``NUMBA_CACHE_DIR``, which this module sets, when it
is unset, before numba is imported: ``build/numba`` of the source checkout, else
``$XDG_CACHE_HOME/bbn/numba`` (``~/.cache/bbn/numba``), never inside the installed package.

Rounding test hook: the kernels take an int64 array `noise` (empty in use); integers k in
{-2..2} there multiply every linear-solve output and every ``P @ V`` product by ``1 + k * 2**-52``
(k taken in turn, cyclically), as ``tests/test_ulp.py`` does to the numpy kernels of
`bbn.world.kernels` (the callers pass `bbn.world.kernels.ULP_NOISE`).

Importing this module compiles the kernels, or loads them from the cache: `bbn.world.kernels.compiled`
imports it on first use and turns a missing or broken numba into one `ImportError`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

__all__ = [
    "OK",
    "SINGULAR",
    "NO_CONVERGENCE",
    "cache_dir",
    "lu_factor",
    "lu_invert_factored",
    "lu_solve_factored",
    "policy_evaluation",
    "policy_iteration",
    "value_iteration",
    "zeta_update",
    "l1_errors",
    "entropy_update",
]

# status codes of the kernels
OK, SINGULAR, NO_CONVERGENCE = 0, 1, 2


def cache_dir() -> Path:
    """Where numba caches the compiled kernels: ``build/numba`` of the source checkout holding this
    module, else the user's cache folder (``$XDG_CACHE_HOME/bbn/numba``)."""
    repo = Path(__file__).resolve().parents[3]
    if (repo / "pyproject.toml").is_file() and (repo / "src" / "bbn").is_dir():
        return repo / "build" / "numba"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "bbn" / "numba"


os.environ.setdefault("NUMBA_CACHE_DIR", str(cache_dir()))  # read by numba when it is first imported

import numba  # noqa: E402

# Eager signatures: C-contiguous float64 / int64 arrays, compiled once (or read from the cache);
# no other types are compiled later.
f1, f2, f3 = numba.float64[::1], numba.float64[:, ::1], numba.float64[:, :, ::1]
i1, i2, i3 = numba.int64[::1], numba.int64[:, ::1], numba.int64[:, :, ::1]
b1 = numba.boolean[::1]
EPS = 2.0**-52


def _jit(signature, **kw):
    return numba.njit(signature, cache=True, nogil=True, fastmath=False, error_model="numpy", **kw)


@_jit(numba.float64(numba.float64, i1, i1), inline="always")
def _noisy(x, noise, pos):
    """x times 1 + k eps, k the next integer of `noise`; x itself when empty."""
    n = noise.size
    if n == 0 or not np.isfinite(x):
        return x
    k = noise[pos[0] % n]
    pos[0] += 1
    return x * (1.0 + k * EPS)


@_jit(numba.float64(f2, numba.int64, f1), inline="always")
def _dot(P, row, V):
    """``P[row] @ V`` with four partial sums (so that it is not latency-bound)."""
    n = V.size
    a0 = a1 = a2 = a3 = 0.0
    j = 0
    while j + 4 <= n:
        a0 += P[row, j] * V[j]
        a1 += P[row, j + 1] * V[j + 1]
        a2 += P[row, j + 2] * V[j + 2]
        a3 += P[row, j + 3] * V[j + 3]
        j += 4
    while j < n:
        a0 += P[row, j] * V[j]
        j += 1
    return (a0 + a1) + (a2 + a3)


#: Rank-one updates of a run's inverse: at most `SM_ROWS` changed rows per evaluation, and a fresh
#: inverse after `SM_REFRESH` updates (each update adds a rounding error of the order of the
#: system's condition number, at most (1 + gamma) / (1 - gamma), times 2**-52; see `policy_iteration`).
SM_ROWS, SM_REFRESH = 8, 32
#: A rank-one update whose denominator is below this is not made: the inverse is computed afresh.
SM_MIN_DENOMINATOR = 1e-8


@_jit(numba.boolean(f2, i1))
def lu_factor(M, perm):
    """LU with partial pivoting of `M` in place (the first row of the largest |pivot|, as LAPACK's
    idamax; unit lower factor below the diagonal,
    upper factor on and above it), the row order in `perm` (n,); False when singular."""
    n = M.shape[0]
    for k in range(n):
        perm[k] = k
    for k in range(n):
        p, big = k, abs(M[k, k])
        for i in range(k + 1, n):
            if abs(M[i, k]) > big:
                p, big = i, abs(M[i, k])
        if not big > 0.0:  # zero or NaN pivot
            return False
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            perm[k], perm[p] = perm[p], perm[k]
        piv = M[k, k]
        for i in range(k + 1, n):
            f = M[i, k] / piv
            M[i, k] = f
            for j in range(k + 1, n):
                M[i, j] -= f * M[k, j]
    return True


@_jit(numba.void(f2, i1, f1, f1))
def lu_solve_factored(LU, perm, b, x):
    """``x = M^-1 b`` from the factors of `lu_factor` (forward, then back substitution)."""
    n = LU.shape[0]
    for i in range(n):
        acc = b[perm[i]]
        for j in range(i):
            acc -= LU[i, j] * x[j]
        x[i] = acc
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for j in range(i + 1, n):
            acc -= LU[i, j] * x[j]
        x[i] = acc / LU[i, i]


@_jit(numba.void(f2, i1, f2, f1, f1))
def lu_invert_factored(LU, perm, inv, e, x):
    """``inv = M^-1`` from the factors of `lu_factor`, one unit vector after the other (`e`, `x`
    (n,) are scratch)."""
    n = LU.shape[0]
    for c in range(n):
        for k in range(n):
            e[k] = 1.0 if k == c else 0.0
        lu_solve_factored(LU, perm, e, x)
        for k in range(n):
            inv[k, c] = x[k]


@_jit(
    numba.int64(
        f3,
        i3,
        f3,
        i3,
        i2,
        f1,
        numba.float64,
        f3,
        i3,
        f3,
        i2,
        f2,
        f1,
        b1,
        f3,
        i2,
        i1,
        i1,
        i1,
        numba.int64,
        i1,
        numba.boolean,
    )
)
def policy_iteration(
    P,
    P_bits,
    r,
    r_bits,
    pi,
    gamma,
    tie_tol,
    Q,
    cP,
    cPf,
    cr,
    cV,
    cg,
    valid,
    cInv,
    cperm,
    cn,
    noise,
    pos,
    max_iter,
    stats,
    improve,
):
    """Howard's policy iteration of every run, warm-started from `pi` (updated in place), Q out;
    with ``improve=False``, only the evaluation of `pi`: its value in `cV`, Q not computed.

    ``P (R, S*A, S)``, ``r (R, S, A)``; `P_bits`, `r_bits` are their int64 views.  Each run keeps its
    last evaluated system: ``cP (R, S, S)`` (bits of its P_pi rows; `cPf` is the same memory as
    float64), ``cr (R, S)`` (bits of r_pi), ``cV (R, S)`` (its value), ``cg (R,)`` (its gamma),
    ``valid (R,)``; and either the LU factors of ``M = I - gamma P_pi`` (in ``cInv (R, S, S)``, the
    row order in ``cperm (R, S)``), marked by ``cn = -1``, or its inverse ``M^-1`` (in `cInv`), with
    ``cn (R,)`` the rank-one updates made to it since it was computed from fresh factors.

    An evaluation compares the run's system with the cached one, row by row:

    * nothing changed: the cached value is the value;
    * at most `SM_ROWS` rows of ``P_pi`` changed (a step changes one pair; a policy switch one row
      per state) and at most `SM_REFRESH` updates were made: each changed row is a rank-one change
      ``e_s d^T`` of the system, and the inverse (computed from the cached factors first, if need
      be) is updated by the Sherman-Morrison formula
      ``M^-1 - (M^-1 e_s)(d^T M^-1) / (1 + d^T M^-1 e_s)`` (O(S^2) instead of a new O(S^3) solve);
    * otherwise (or a denominator below `SM_MIN_DENOMINATOR`) the system is factored afresh by LU
      with partial pivoting (its inverse is computed only if a later evaluation updates it);

    and the value is ``V = M^-1 r_pi`` (by the inverse, or by substitution with the factors).
    ``stats`` += (batched evaluations = the most of any run, fresh factorisations, rank-one updates)."""
    R, S, A = r.shape
    M = np.empty((S, S))
    V = np.empty(S)
    x = np.empty(S)
    e = np.empty(S)
    d = np.empty(S)
    w = np.empty(S)
    u = np.empty(S)
    diff = np.empty(S, dtype=np.int64)
    tol_imp = max(tie_tol, 1e-12)
    most = 0
    for i in range(R):
        g = gamma[i]
        Pi, ri, Qi, Inv, perm = P[i], r[i], Q[i], cInv[i], cperm[i]
        n_eval = 0
        while True:
            n_eval += 1
            # which rows of the evaluated system differ from the cached one
            known = valid[i] and cg[i] == g
            nd = 0
            r_same = known
            if known:
                for s in range(S):
                    row = s * A + pi[i, s]
                    if r_bits[i, s, pi[i, s]] != cr[i, s]:
                        r_same = False
                    for t in range(S):
                        if P_bits[i, row, t] != cP[i, s, t]:
                            diff[nd] = s
                            nd += 1
                            break
            if known and nd == 0 and r_same:
                for s in range(S):
                    V[s] = cV[i, s]
            else:
                fresh = not known or nd > SM_ROWS or max(cn[i], 0) + nd > SM_REFRESH
                if not fresh and nd > 0 and cn[i] < 0:  # the inverse from the cached factors
                    for t in range(S):
                        for c in range(S):
                            M[t, c] = Inv[t, c]
                    lu_invert_factored(M, perm, Inv, e, x)
                    cn[i] = 0
                if not fresh:
                    for j in range(nd):  # Sherman-Morrison, one changed row after the other
                        s = diff[j]
                        row = s * A + pi[i, s]
                        for t in range(S):  # d = (new row - old row) of I - g P_pi
                            d[t] = -g * (Pi[row, t] - cPf[i, s, t])
                        for c in range(S):
                            w[c] = 0.0
                        for t in range(S):  # w = d^T M^-1 (a changed row has few non-zero entries)
                            dt = d[t]
                            if dt != 0.0:
                                for c in range(S):
                                    w[c] += dt * Inv[t, c]
                        den = 1.0 + w[s]
                        if not abs(den) >= SM_MIN_DENOMINATOR:
                            fresh = True
                            break
                        for t in range(S):
                            u[t] = Inv[t, s] / den
                        for t in range(S):
                            ut = u[t]
                            for c in range(S):
                                Inv[t, c] -= ut * w[c]
                        for t in range(S):
                            cP[i, s, t] = P_bits[i, row, t]
                        cn[i] += 1
                        stats[2] += 1
                if fresh:
                    for s in range(S):
                        row = s * A + pi[i, s]
                        for t in range(S):
                            Inv[s, t] = (1.0 if s == t else 0.0) - Pi[row, t] * g  # I - g P_pi
                            cP[i, s, t] = P_bits[i, row, t]
                    if not lu_factor(Inv, perm):
                        valid[i] = False
                        return SINGULAR
                    cn[i] = -1
                    stats[1] += 1
                for s in range(S):
                    x[s] = ri[s, pi[i, s]]
                    cr[i, s] = r_bits[i, s, pi[i, s]]
                if cn[i] < 0:
                    lu_solve_factored(Inv, perm, x, V)
                else:
                    for s in range(S):  # V = M^-1 r_pi
                        acc = 0.0
                        for t in range(S):
                            acc += Inv[s, t] * x[t]
                        V[s] = acc
                for s in range(S):
                    V[s] = _noisy(V[s], noise, pos)
                    cV[i, s] = V[s]
                cg[i] = g
                valid[i] = True
            if not improve:
                break
            for s in range(S):
                for a in range(A):
                    Qi[s, a] = ri[s, a] + g * _noisy(_dot(Pi, s * A + a, V), noise, pos)
            switched = False
            for s in range(S):  # improvement: keep pi(s) unless the best is better by more than the tolerance
                q_pi = Qi[s, pi[i, s]]
                best = Qi[s, 0]
                for a in range(1, A):
                    if Qi[s, a] > best:
                        best = Qi[s, a]
                if best > q_pi + tol_imp * (1.0 + abs(q_pi)):
                    cut = best - tie_tol * (1.0 + abs(best))
                    for a in range(A):  # the lowest index tied with the best (bbn.world.ties.argmax_first)
                        if Qi[s, a] == best or (tie_tol != 0.0 and Qi[s, a] >= cut):
                            pi[i, s] = a
                            break
                    switched = True
            if not switched:
                break
            if n_eval >= max_iter:
                return NO_CONVERGENCE
        most = max(most, n_eval)
    stats[0] += most
    return OK


@_jit(numba.int64(f3, f3, i2, f1, f2, i1, i1))
def policy_evaluation(P, r, pi, gamma, V_out, noise, pos):
    """The exact value of each run's policy `pi` (R, S): solve ``(I - gamma P_pi) V = r_pi`` into
    `V_out` (R, S), with ``P (R, S*A, S)``, ``r (R, S, A)``; SINGULAR when a system is."""
    R, S, A = r.shape
    M = np.empty((S, S))
    perm = np.empty(S, dtype=np.int64)
    b = np.empty(S)
    V = np.empty(S)
    for i in range(R):
        g = gamma[i]
        for s in range(S):
            row = s * A + pi[i, s]
            for t in range(S):
                M[s, t] = (1.0 if s == t else 0.0) - P[i, row, t] * g  # I - g P_pi
            b[s] = r[i, s, pi[i, s]]
        if not lu_factor(M, perm):
            return SINGULAR
        lu_solve_factored(M, perm, b, V)
        for s in range(S):
            V_out[i, s] = _noisy(V[s], noise, pos)
    return OK


@_jit(numba.float64(f2, numba.int64, i2, i1, f1), inline="always")
def _sparse_dot(P, row, cols, ncols, V):
    """`_dot` over the non-zero entries of ``P[row]`` only (their columns ``cols[row, :ncols[row]]``,
    increasing): each product goes to the partial sum `_dot` gives it, in the same order, and a
    zero entry adds nothing to a sum of finite values, so the result is `_dot`'s, bit for bit."""
    n = V.size
    full = n - n % 4
    a0 = a1 = a2 = a3 = 0.0
    for k in range(ncols[row]):
        j = cols[row, k]
        x = P[row, j] * V[j]
        m = j % 4 if j < full else 0
        if m == 0:
            a0 += x
        elif m == 1:
            a1 += x
        elif m == 2:
            a2 += x
        else:
            a3 += x
    return (a0 + a1) + (a2 + a3)


@_jit(numba.int64(f3, f3, f3, f1, f1, i1, i1, f2))
def value_iteration(P, r, Q, gamma, tol, noise, pos, work):
    """Value iteration of every run from its Q (updated in place): ``Q <- r + gamma P max_a Q``
    until the run's sup-norm change is below its `tol`; returns the sweeps of the slowest run.

    A learned model's rows have few non-zero entries (the next states seen), and a run sweeps many
    times per call: each run's non-zero columns are listed once, and every sweep's products run
    over them only (`_sparse_dot`: the bits of the dense products, for finite values)."""
    R, S, A = r.shape
    V = np.empty(S)
    cols = np.empty((S * A, S), dtype=np.int64)
    ncols = np.empty(S * A, dtype=np.int64)
    most = 0
    for i in range(R):
        g, Pi, ri, Qi = gamma[i], P[i], r[i], Q[i]
        for row in range(S * A):
            n = 0
            for j in range(S):
                if Pi[row, j] != 0.0:
                    cols[row, n] = j
                    n += 1
            ncols[row] = n
        sweeps = 0
        while True:
            sweeps += 1
            finite = True
            for s in range(S):
                best = Qi[s, 0]
                for a in range(1, A):
                    if Qi[s, a] > best:
                        best = Qi[s, a]
                V[s] = best
                if not np.isfinite(best):
                    finite = False
            residual = 0.0
            for s in range(S):
                for a in range(A):
                    row = s * A + a
                    dot = _sparse_dot(Pi, row, cols, ncols, V) if finite else _dot(Pi, row, V)
                    q = ri[s, a] + g * _noisy(dot, noise, pos)
                    d = abs(q - Qi[s, a])
                    if not d <= residual:  # NaN propagates, as in np.max
                        residual = d
                    work[s, a] = q
            for s in range(S):
                for a in range(A):
                    Qi[s, a] = work[s, a]
            if not residual >= tol[i]:
                break
        most = max(most, sweeps)
    return most


@_jit(numba.float64(f1, numba.int64, numba.int64))
def _sum(a, lo, n):
    """``a[lo:lo+n].sum()`` in numpy's order (its pairwise summation of a contiguous row: eight
    partial sums in blocks of 8, then the rest; rows over 128 split in halves), so that it gives
    numpy's bits."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    if n > 128:
        n2 = n // 2
        n2 -= n2 % 8
        return _sum(a, lo, n2) + _sum(a, lo + n2, n - n2)
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@_jit(numba.types.UniTuple(numba.float64, 3)(f1, numba.float64, f1, f1))
def _loo(c, prior, loss, work):
    """(N, CV, var) of `bbn.agents.equations.loo_log_losses` for one count row `c`, the same
    operations in the same order (`loss` and `work` are scratch of c's size)."""
    S = c.size
    n = _sum(c, 0, S)
    denom = max(n - 1.0, 0.0) + S * prior
    log_denom = math.log(denom)
    for t in range(S):
        loss[t] = -math.log(max(c[t] - 1.0, 0.0) + prior) + log_denom
        work[t] = c[t] * loss[t]
    safe_n = n if n > 0 else 1.0
    cv = _sum(work, 0, S) / safe_n
    for t in range(S):
        dev = loss[t] - cv
        work[t] = c[t] * (dev * dev)
    return n, cv, _sum(work, 0, S) / safe_n


@_jit(numba.void(f2, i2, i1, i1, f1, i1, f1, f1, f1, f1, f1, i1, i1))
def zeta_update(n_sas, recent, f, s_next, n_sa, k, alpha, prior, initial, floor, out, noise, pos):
    """The zeta agents' update after a step (`bbn.agents.planning`), one run after the other: the
    visited pair ``f[j]`` of run j records `s_next[j]` in its ring buffer of the last ``k[j]``
    next states (`recent`, slot ``(n - 1) % k``), and its empirical learning progress
    (`bbn.agents.equations.zeta_from_counts`, the same operations in the same order) goes to
    ``out[j]``.  ``n_sas (R*S*A, S)``, ``n_sa (R*S*A,)`` are the counts after the step; the other
    arrays hold one value per run."""
    R = f.size
    S = n_sas.shape[1]
    c = np.empty(S)
    old = np.empty(S)
    work = np.empty(S)
    loss = np.empty(S)
    for j in range(R):
        fj, kj = f[j], k[j]
        recent[fj, (int(n_sa[fj]) - 1) % kj] = s_next[j]
        for t in range(S):
            c[t] = n_sas[fj, t]
            old[t] = c[t]
        for q in range(kj):  # D without its last k samples
            old[recent[fj, q]] -= 1.0
        n, cv_all, var_all = _loo(c, prior[j], loss, work)
        _, cv_old, _ = _loo(old, prior[j], loss, work)
        z = cv_old - cv_all + alpha[j] * math.sqrt(var_all)
        if n > kj:
            z = z if not z < floor[j] else floor[j]  # np.maximum (NaN stays NaN)
        else:
            z = initial[j]
        out[j] = _noisy(z, noise, pos)


@_jit(numba.void(f2, f2, i1, f1, f2, numba.int64))
def l1_errors(p_hat, P, rows, err, l1, t):
    """The transition error after step `t`: ``err[f] = sum_s' |p_hat[f, s'] - P[f, s']|`` for the rows
    `rows` (flat pair indices; empty: every row), then ``l1[i, t]`` = the mean of run i's (S*A) errors.
    numpy's operations in numpy's order (its pairwise sums), so the same bits as
    ``np.abs(p_hat - P).sum(axis=1)`` and ``err.reshape(R, -1).mean(axis=1)``."""
    S = P.shape[1]
    R = l1.shape[0]
    n = err.size // R
    work = np.empty(S)
    for j in range(rows.size if rows.size else err.size):
        f = rows[j] if rows.size else j
        for k in range(S):
            work[k] = abs(p_hat[f, k] - P[f, k])
        err[f] = _sum(work, 0, S)
    for i in range(R):
        l1[i, t] = _sum(err, i * n, n) / n


@_jit(numba.void(f2, i1, f1, f1, i1, i1))
def entropy_update(n_sas, f, entropy, r_int, noise, pos):
    """BBN's internal reward after a step (eq. 7), one run after the other: the entropy of the
    visited pair ``f[j]``'s next-state counts (`bbn.agents.equations.entropy_from_counts`, numpy's
    operations in numpy's order), ``r_int[j]`` = its change since the pair's last visit, and
    ``entropy[f[j]]`` = the new entropy.  ``n_sas (R*S*A, K)`` holds the counts after the step."""
    K = n_sas.shape[1]
    work = np.empty(K)
    for j in range(f.size):
        fj = f[j]
        for k in range(K):
            c = n_sas[fj, k]
            work[k] = c * math.log(c) if c > 0 else 0.0
        n = _sum(n_sas[fj], 0, K)
        safe = n if n > 0 else 1.0
        h = math.log(safe) - _sum(work, 0, K) / safe
        if n > 0:
            h = h if not h < 0.0 else 0.0  # np.maximum(h, 0) (NaN stays NaN)
        else:
            h = 0.0
        h = _noisy(h, noise, pos)
        r_int[j] = h - entropy[fj]
        entropy[fj] = h
