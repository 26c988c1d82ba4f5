"""The floating-point kernels whose last bits may differ between CPUs.

The BLAS and LAPACK routines behind a matrix product or a linear solve are picked by CPU
(OpenBLAS dispatches on the core type), so their results can differ in the last bits from one
machine to another.  The planners and the Bellman backups call them through this module, and
nowhere else, for two reasons: no decision may depend on those bits (every choice goes through
the tie rule of `bbn.world.ties`), and the test that proves it (``tests/test_ulp.py``) perturbs
the output of each kernel listed in `KERNELS` by a few ulps and checks that every trajectory is
unchanged.  Call them as ``kernels.solve(...)`` (an attribute of this module), not by a name
imported from it, so that the test's perturbation reaches every caller.

The planners' kernels are compiled (`bbn.world.compiled`, numba): `compiled` loads them (compiling
them, or reading numba's cache) on first use, and turns a missing or broken numba into one ImportError.
A compiled stacked product was measured and not kept: on the agents' stacks of 25-column matrices
it was no faster than numpy's (1.01 ms against 0.99 ms for 700 runs x 100 rows) and slower for 20
runs (the call's overhead). Nor was a fused compiled Bellman sweep over each row's non-zero entries
(a learned row has about 5 of 25): for 700 runs x 100 rows of 5 non-zeros, 0.99 ms summing them in
order and 3.4 ms keeping the four-sum's bits (a branch per product), against numpy's 0.74 ms for
``max``, the product and the masked sum (the column lists double the memory the sweep reads).
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from types import ModuleType
from typing import Any, Callable, Iterator

import numpy as np

__all__ = ["KERNELS", "ULP_NOISE", "solve", "matvec", "compiled", "compile_seconds", "ulp_noise"]

_FIX = "install the pinned environment: `make venv`, or `pip install -r environment.txt`"
_COMPILED: ModuleType | None = None
_COMPILE_S: float | None = None


def compiled() -> ModuleType:
    """The module of compiled kernels, `bbn.world.compiled`, imported (so compiled, or read from
    numba's cache) on first use; a missing or broken numba raises one ImportError naming the fix.

    A first Ctrl-C while numba compiles is held back until the kernels are loaded, then delivered
    to the handler that was in place: a KeyboardInterrupt raised inside numba's compiler callbacks
    is swallowed there ("Exception ignored ...") and the process would go on, or end with a
    compiler trace. The wait is the compile time, once per machine (`compile_seconds`); a second
    Ctrl-C goes to that handler at once."""
    global _COMPILED, _COMPILE_S
    if _COMPILED is None:
        t0 = time.perf_counter()
        with _sigint_held() as held:
            module, error = _import_compiled()
        if held:  # to the restored handler: KeyboardInterrupt, or its exit (a handler may also return)
            signal.raise_signal(signal.SIGINT)
        if module is None:
            raise error or ImportError(_FIX)
        _COMPILED, _COMPILE_S = module, time.perf_counter() - t0
    return _COMPILED


def _import_compiled() -> tuple[ModuleType | None, BaseException | None]:
    """Import `bbn.world.compiled`: (module, None), or (None, the one-line error to raise)."""
    try:
        from . import compiled as module
    except (ImportError, OSError) as exc:  # numba missing, or llvmlite's library does not load
        return None, ImportError(f"the compiled kernels need numba ({type(exc).__name__}: {exc}); {_FIX}")
    except Exception as exc:  # a broken compiler: one line, not a compiler trace
        if type(exc).__name__ == "TypingError":  # a bug of the kernels, not of the installation
            raise
        first = (str(exc).strip().splitlines() or [""])[0]
        return None, ImportError(f"numba could not compile the kernels ({type(exc).__name__}: {first}); {_FIX}")
    return module, None


@contextlib.contextmanager
def _sigint_held() -> Iterator[list[int]]:
    """Record a first SIGINT instead of acting on it, for the block (main thread only: elsewhere
    Python runs no signal handler); yields the list of signals held.  A second one restores the
    handler that was in place and calls it (the user insists)."""
    held: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield held
        return
    previous = signal.getsignal(signal.SIGINT)
    if previous in (signal.SIG_IGN, None):  # ignored (or set outside Python): nothing to hold back
        yield held
        return

    def hold(signum: int, frame: Any) -> None:
        held.append(signum)
        if len(held) > 1:  # (and again after the block, should a compiler callback swallow it)
            signal.signal(signal.SIGINT, previous)
            if callable(previous):
                previous(signum, frame)
            else:  # SIG_DFL
                signal.raise_signal(signum)

    signal.signal(signal.SIGINT, hold)
    try:
        yield held
    finally:
        signal.signal(signal.SIGINT, previous)


#: Integers k in {-2..2} of the rounding test (empty in use): the compiled kernels multiply every
#: float they output (each linear-solve value, ``P @ V`` product, zeta, entropy) by ``1 + k * 2**-52``,
#: k taken in turn (``tests/test_ulp.py`` fills it; `bbn.world.compiled`).
ULP_NOISE = np.zeros(0, dtype=np.int64)


def ulp_noise() -> tuple[np.ndarray, np.ndarray]:
    """The rounding test's perturbations (`ULP_NOISE`, read at each call) and a fresh position in
    them, for a compiled kernel's ``noise, pos`` arguments."""
    return np.ascontiguousarray(ULP_NOISE, dtype=np.int64), np.zeros(1, dtype=np.int64)


def compile_seconds() -> float | None:
    """Seconds the first `compiled` call took (compiling, or loading from the cache); None before."""
    return _COMPILE_S


# The gufunc behind np.linalg.solve, called without its per-call checks (the same LAPACK routine,
# the same numbers; about 2x faster on the planners' stacks of 25x25 systems).  numpy has no public
# name for it; when its layout changes, `solve` falls back to np.linalg.solve, and
# tests/world/test_kernels.py pins that both give identical bits.
try:
    from numpy.linalg import _umath_linalg  # noqa: PLC2701 (no public name: see above)

    _GUFUNC_SOLVE: Callable[..., Any] | None = _umath_linalg.solve
except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    _GUFUNC_SOLVE = None


def solve(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(M, b)`` for stacks of float64 systems ``M (n, S, S)``, ``b (n, S, 1)``;
    a singular system raises `numpy.linalg.LinAlgError`."""
    if _GUFUNC_SOLVE is not None:
        with np.errstate(invalid="ignore"):  # a singular system: NaN here, np.linalg.solve raises below
            x = _GUFUNC_SOLVE(M, b, signature="dd->d")
        if math.isfinite(x.sum()):
            return x
    return np.linalg.solve(M, b)  # its checks and errors


def matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``M @ v``: stacked matrix products (BLAS), e.g. ``P (R, S*A, S) @ V (R, S, 1)``."""
    return M @ v


#: Names of the kernels above: the functions the rounding test perturbs.
KERNELS = ("solve", "matvec")
