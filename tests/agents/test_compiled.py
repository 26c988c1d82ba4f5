"""The compiled kernels' installation: their cache lives outside the package, a missing numba is one
line naming the fix, and the LU solve is a linear solve."""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import bbn
import bbn.agents.planners as planners
import bbn.world
from bbn.world import kernels


def test_cache_is_outside_the_installed_package():
    import numba

    compiled = planners.kernels()
    package = Path(bbn.__file__).resolve().parent
    for cache in (Path(numba.config.CACHE_DIR).resolve(), compiled.cache_dir().resolve()):
        assert package not in (cache, *cache.parents)


def test_missing_numba_is_one_line_naming_the_fix(monkeypatch):
    monkeypatch.setitem(sys.modules, "numba", None)  # what `import numba` does when it is not installed
    monkeypatch.delitem(sys.modules, "bbn.world.compiled")
    monkeypatch.delattr(bbn.world, "compiled")
    monkeypatch.setattr(kernels, "_COMPILED", None)
    with pytest.raises(ImportError, match="numba.*make venv") as info:
        planners.PolicyIteration(2, 3, 2)
    assert "\n" not in str(info.value) and info.value.__cause__ is None


@pytest.fixture
def default_sigint():
    """Ctrl-C raises KeyboardInterrupt, however pytest was started (SIGINT may be ignored)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def _loading(monkeypatch, import_compiled):
    monkeypatch.setattr(kernels, "_COMPILED", None)
    monkeypatch.setattr(kernels, "_COMPILE_S", None)
    monkeypatch.setattr(kernels, "_import_compiled", import_compiled)


def test_ctrl_c_while_compiling_is_delivered_after_loading(monkeypatch, default_sigint):
    """numba's compiler calls back into Python, and a KeyboardInterrupt raised in such a callback is
    swallowed ("Exception ignored ..."): the load holds Ctrl-C back and delivers it when it is done."""
    loaded = []

    def compiling_with_a_callback():
        try:  # what a ctypes callback does with the exception of a signal handler
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here
        except KeyboardInterrupt:
            pass
        loaded.append(True)
        return object(), None

    _loading(monkeypatch, compiling_with_a_callback)
    with pytest.raises(KeyboardInterrupt):
        kernels.compiled()
    assert loaded and kernels._COMPILED is None and signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_second_ctrl_c_while_compiling_is_not_held(monkeypatch, default_sigint):
    def compiling():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # held
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # delivered at once: KeyboardInterrupt here
        pytest.fail("the second Ctrl-C was held too")

    _loading(monkeypatch, compiling)
    with pytest.raises(KeyboardInterrupt):
        kernels.compiled()
    assert kernels._COMPILED is None and signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_handler_that_returns_lets_the_load_finish(monkeypatch):
    seen, module = [], object()

    def compiling():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        return module, None

    _loading(monkeypatch, compiling)
    previous = signal.signal(signal.SIGINT, lambda signum, frame: seen.append(signum))
    try:
        assert kernels.compiled() is module
    finally:
        signal.signal(signal.SIGINT, previous)
    assert seen == [signal.SIGINT] and kernels.compile_seconds() is not None


@pytest.mark.parametrize("seed", range(5))
def test_lu_factors_solve_and_invert(seed):
    rng = np.random.default_rng(seed)
    n = 25
    M = np.eye(n) - 0.95 * rng.dirichlet(np.ones(n), size=n)
    M[[0, 3]] = M[[3, 0]]  # pivoting needed
    b = rng.normal(size=n)
    k = planners.kernels()
    LU, perm, x, inv = M.copy(), np.empty(n, dtype=np.int64), np.empty(n), np.empty((n, n))
    assert k.lu_factor(LU, perm)
    k.lu_solve_factored(LU, perm, b, x)
    np.testing.assert_allclose(x, np.linalg.solve(M, b), rtol=1e-12, atol=1e-13)
    k.lu_invert_factored(LU, perm, inv, np.empty(n), np.empty(n))
    np.testing.assert_allclose(inv, np.linalg.inv(M), rtol=1e-12, atol=1e-13)
    assert not k.lu_factor(np.zeros((n, n)), perm)  # singular


@pytest.mark.parametrize("S", [3, 8, 25, 130])
def test_l1_errors_are_numpys_bits(S):
    """The compiled transition error gives the bits of the numpy expressions it replaces (its sums
    in numpy's pairwise order), for some rows and for every row."""
    rng = np.random.default_rng(S)
    R, A = 4, 5
    p_hat, P = rng.dirichlet(np.ones(S), size=R * S * A), rng.dirichlet(np.ones(S), size=R * S * A)
    err, l1 = np.abs(p_hat - P).sum(axis=1), np.zeros((R, 7))
    p_hat[[3, 40]] = rng.dirichlet(np.ones(S), size=2)
    want = err.copy()
    want[[3, 40]] = np.abs(p_hat[[3, 40]] - P[[3, 40]]).sum(axis=1)
    planners.kernels().l1_errors(p_hat, P, np.array([3, 40]), err, l1, 2)
    assert err.tobytes() == want.tobytes()
    assert l1[:, 2].tobytes() == want.reshape(R, -1).mean(axis=1).tobytes()
    planners.kernels().l1_errors(p_hat, P, np.zeros(0, dtype=np.int64), err, l1, 6)  # every row
    assert err.tobytes() == np.abs(p_hat - P).sum(axis=1).tobytes()


@pytest.mark.parametrize("K", [1, 5, 25, 200])
def test_entropy_update_is_the_equation(K):
    """BBN's compiled internal reward: the entropy of each visited pair's counts as
    `bbn.agents.equations.entropy_from_counts` gives it (to the last bit but where the C library's
    logarithm and numpy's differ), its change since the last visit, the entropy stored."""
    from bbn.agents.equations import entropy_from_counts

    rng = np.random.default_rng(K)
    counts = rng.integers(0, 4, size=(12, K)).astype(float)
    counts[0] = 0.0  # an untried pair
    entropy = rng.random(12)
    f = np.array([0, 3, 7, 11])
    old, want = entropy[f].copy(), entropy_from_counts(counts[f])
    r_int = np.empty(4)
    planners.kernels().entropy_update(counts, f, entropy, r_int, np.zeros(0, dtype=np.int64), np.zeros(1, np.int64))
    np.testing.assert_allclose(entropy[f], want, rtol=1e-15, atol=0)
    np.testing.assert_allclose(r_int, want - old, rtol=1e-14, atol=1e-15)
    assert entropy[0] == 0.0
