r"""BBN with KL-UCB in lieu of UCB (the paper's section 6; Garivier & Cappé 2011).

Eq. (5) selects ``argmax_a Q(s,a) + C sqrt(log n(s) / n(s,a))``.  KL-UCB replaces
the Hoeffding bonus by the Bernoulli KL confidence bound of `bbn.agents.klucb.klucb_index`,
which needs means in [0, 1].  Q is not in [0, 1], so the index is computed in
three beats (`klucb_q_index`):

1. **Map** Q to ``p = (Q - lo) / W`` in [0, 1], ``W = hi - lo`` (clipped):

   - ``q_map="bounds"`` (default): the a-priori interval of Q, known before any
     data from the reward bounds ``[r_min, r_max]`` (the grid: -1, +1), the
     internal-reward bound ``log S`` and gamma (and delta) -- see `q_interval`.
     For eq. 5: ``cr_e`` is a mean arrival reward in [r_min, r_max] and ``cr_i``
     (the mean or sum of the entropy changes, which telescopes to
     ``Entropy_t / n`` or ``Entropy_t``) lies in [0, log S], so the Bellman
     fixed point is in ``[r_min / (1-gamma), (r_max + log S) / (1-gamma)]``
     = [-20, 84.4] (width W = 104.4) for the grid at gamma 0.95.
   - ``q_map="state-range"``: data-driven, per run and state: the min and max of Q
     over the arms tried so far, widened by ``range_pad`` times that spread on each
     side.  The widening is necessary: with ``range_pad=0`` the greedy arm maps to
     p = 1, whose KL-UCB index is 1, the upper end, so no other arm can ever
     beat it and the agent is greedy among tried arms (tested).

2. **Budget** ``beta = 2 (C / W)^2 (log n(s) + klucb_c * log log n(s))`` (the
   log-log term only where ``log n(s) > 1``).  This is where C goes, chosen so C
   keeps its meaning of eq. 5: by Pinsker's inequality ``kl(p, q) >= 2 (q - p)^2``,
   so the KL-UCB index is at most ``p + sqrt(beta / (2 n))``, which mapped back to Q
   units is *exactly* eq. 5's UCB index ``Q + C sqrt(log n(s) / n(s,a))`` (with
   ``klucb_c = 0``).  KL-UCB is therefore never more optimistic than UCB with the
   same C; for small bonuses its bonus is about ``sqrt(4 p (1 - p))`` times UCB's
   (smaller near the ends of the interval), and it never exceeds ``hi``.  The
   textbook KL-UCB budget ``log n(s)`` on the interval is the special case
   ``C = W / sqrt 2`` (73.8 for the grid with the default bounds).

3. **Index** ``lo + W * klucb_index(p, n(s,a), beta)``; ``+inf`` for an untried arm
   (``n(s,a) = 0``), as for UCB.  For eq. 6, `BBNNSAgent` passes the discounted
   count ``n(s,a) delta^dt`` as ``n(s,a)`` and the undiscounted ``n(s)``.

`klucb_q_index` is registered as the index ``"kl-ucb"`` (with the grid's default
bounds, so ``--set bbn.index=kl-ucb`` works too); agents ``bbn-klucb`` and
``bbn-ns-klucb`` bind the bounds of their own config (gamma, delta, reading,
``r_min``, ``r_max``, S) and the other fields below.

Cost: 20 bisection steps of `klucb_index` on the (R, A) array every step, about
115 us per call for (20, 5) on the reference machine against 7 us for `ucb_index`:
with 20 runs BBN goes from about 180k to 80k agent-steps per second
(``python -m bbn.report.bench --no-experiments --agents bbn bbn-klucb``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable, ClassVar, Literal

import numpy as np

from .base import AgentConfig, check_choice, check_nonneg, per_run_fields, run_values
from .bbn import BBNAgent, BBNConfig, BBNNSAgent, BBNNSConfig, register_index, resolve_index
from .klucb import klucb_index

__all__ = [
    "DEFAULT_Q_BOUNDS",
    "q_interval",
    "klucb_budget",
    "klucb_q_index",
    "bind_index",
    "KLUCBFields",
    "BBNKLUCBConfig",
    "BBNNSKLUCBConfig",
    "BBNKLUCBAgent",
    "BBNNSKLUCBAgent",
]


def q_interval(
    gamma: float,
    n_states: int,
    r_min: float = -1.0,
    r_max: float = 1.0,
    *,
    reading: str | None = None,
    delta: float | None = None,
) -> tuple[float, float]:
    """The a-priori interval ``(lo, hi)`` of the quality the bandit index sees.

    ``H = log n_states`` bounds the entropy of eq. 7 and ``|r_i|`` of one step.

    - eq. 5 (``reading=None``): ``cr_i + cr_e`` in ``[r_min, r_max + H]``, so
      ``Q`` in ``[r_min / (1-gamma), (r_max + H) / (1-gamma)]``.
    - eq. 6 ``"as-written"``: ``Q_ns = r_last + delta^dt Q_{t0}`` with ``r_last``
      in ``[r_min - H, r_max + H]`` and ``Q_{t0}`` as above.
    - eq. 6 ``"recursive"``: a discounted sum (factor <= delta) of ``r_last``:
      ``[(r_min - H) / (1-delta), (r_max + H) / (1-delta)]``.
    - eq. 6 ``"discounted-ucb"``: the Bellman fixed point of a discounted mean of
      ``r_i + r_e``: ``[(r_min - H) / (1-gamma), (r_max + H) / (1-gamma)]``.

    >>> lo, hi = q_interval(0.95, 25)
    >>> round(lo, 6), round(hi, 4)
    (-20.0, 84.3775)
    """
    if not 0.0 < gamma < 1.0:
        raise ValueError(f"`gamma` must be in (0, 1); got {gamma}")
    if int(n_states) != n_states or n_states < 1:
        raise ValueError(f"`n_states` must be a positive integer; got {n_states}")
    if not r_max > r_min:
        raise ValueError(f"`r_max` must be > `r_min`; got r_min={r_min}, r_max={r_max}")
    H = math.log(n_states)
    g = 1.0 - gamma
    if reading is None:
        return r_min / g, (r_max + H) / g
    if reading == "as-written":
        return (r_min - H) + min(r_min, 0.0) / g, (r_max + H) + max(r_max + H, 0.0) / g
    if reading == "recursive":
        if delta is None or not 0.0 < delta < 1.0:
            raise ValueError(f"`delta` must be in (0, 1); got {delta}")
        return (r_min - H) / (1.0 - delta), (r_max + H) / (1.0 - delta)
    if reading == "discounted-ucb":
        return (r_min - H) / g, (r_max + H) / g
    raise ValueError(f"`reading` must be None, as-written, recursive or discounted-ucb; got {reading!r}")


#: ``(lo, hi)`` of Q for the paper's grid (25 states, rewards in [-1, 1]) at gamma 0.95:
#: the bounds of the registered index ``"kl-ucb"``.
DEFAULT_Q_BOUNDS: tuple[float, float] = q_interval(0.95, 25)


def klucb_budget(n_s: np.ndarray, scale: np.ndarray | float, c: float = 0.0) -> np.ndarray:
    """``beta = scale * (log n_s + c * log log n_s)`` (the log-log term only where ``log n_s > 1``).

    ``n_s < 1`` counts as 1 (``beta = 0``: the index is the mean), as `ucb_index` does.

    >>> float(klucb_budget(np.exp(np.e), 2.0, c=1.0))  # 2 * (e + log e)
    7.43656365691809
    """
    log_n = np.log(np.maximum(np.asarray(n_s, dtype=float), 1.0))
    if np.any(c):  # per-run c: where c = 0, log_n + 0 * (...) is log_n, bit for bit
        log_n = log_n + c * np.log(np.maximum(log_n, 1.0))
    return scale * log_n


def klucb_q_index(
    q: np.ndarray,
    n_s: np.ndarray,
    n_sa: np.ndarray,
    C: float,
    *,
    q_low: float | np.ndarray = DEFAULT_Q_BOUNDS[0],
    q_high: float | np.ndarray = DEFAULT_Q_BOUNDS[1],
    c: float = 0.0,
    q_map: str = "bounds",
    range_pad: float = 0.5,
) -> np.ndarray:
    """KL-UCB index of Q for eq. 5/6, shaped like the INDICES entries.

    Parameters
    ----------
    q : (R, A) quality of each arm.
    n_s : (R,) visits of the state (the ``n(s)`` of eq. 5).
    n_sa : (R, A) pulls of each arm (eq. 6: the discounted count); 0 means untried.
    C : exploration weight; ``beta = 2 (C / W)^2 (log n_s + c log log n_s)``.
    q_low, q_high : the interval of ``q_map="bounds"`` (default: `DEFAULT_Q_BOUNDS`).
    c : the log-log coefficient of Garivier & Cappé (0, as they use in practice).
    q_map : ``"bounds"`` or ``"state-range"`` (per row: [min, max] of q over tried
        arms, widened by ``range_pad`` times the spread on each side).
    range_pad : widening of ``"state-range"``.

    Returns
    -------
    (R, A) index in Q units, in ``[q, hi]`` (``q`` clipped to the interval), ``+inf``
    where ``n_sa == 0``.

    With ``n_s = e`` (``log n_s = 1``) and ``C = W / 2`` the budget is 1/2; for an arm
    with one pull at the lower bound (``p = 0``), ``kl(0, x) = -log(1 - x) = 1/2``
    gives ``x = 1 - exp(-1/2)``:

    >>> idx = klucb_q_index(np.array([[0.0, 1.0, 0.0]]), np.array([np.e]),
    ...                     np.array([[1.0, 5.0, 0.0]]), C=0.5, q_low=0.0, q_high=1.0)
    >>> bool(abs(idx[0, 0] - (1 - np.exp(-0.5))) < 1e-6), float(idx[0, 1]), float(idx[0, 2])
    (True, 1.0, inf)
    """
    q = np.asarray(q, dtype=float)
    n_sa = np.asarray(n_sa, dtype=float)
    n_s = np.asarray(n_s, dtype=float)[..., None]  # broadcast against the arm axis
    lo, width = _q_interval(q, n_sa, q_map, q_low, q_high, range_pad)
    degenerate = width <= 0.0  # state-range with one tried value: no interval, index = q
    safe_width = np.where(degenerate, 1.0, width)
    p = np.clip((q - lo) / safe_width, 0.0, 1.0)  # step 1: map
    beta = klucb_budget(n_s, 2.0 * (C / safe_width) ** 2, c)  # step 2: C scales the budget (Pinsker)
    index = lo + safe_width * klucb_index(p, n_sa, beta)  # step 3: KL-UCB, inf where n_sa == 0
    return np.where(degenerate & (n_sa > 0), q, index)


def _q_interval(
    q: np.ndarray, n_sa: np.ndarray, q_map: str, q_low: float | np.ndarray, q_high: float | np.ndarray, range_pad: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, width)`` of the interval `klucb_q_index` maps Q onto [0, 1] with (`q_map`)."""
    if q_map == "bounds":
        return np.asarray(q_low, dtype=float), np.asarray(q_high - q_low, dtype=float)
    if q_map == "state-range":
        tried = n_sa > 0
        q_hi = np.where(tried, q, -np.inf).max(axis=-1, keepdims=True)
        q_lo = np.where(tried, q, np.inf).min(axis=-1, keepdims=True)
        spread = np.where(np.isfinite(q_hi), q_hi - q_lo, 0.0)  # no tried arm: every index is inf
        return np.where(np.isfinite(q_lo), q_lo, 0.0) - range_pad * spread, (1.0 + 2.0 * range_pad) * spread
    raise ValueError(f"`q_map` must be one of bounds, state-range; got {q_map!r}")


register_index("kl-ucb", klucb_q_index)


# -- configs ----------------------------------------------------------------------------------
_KLUCB_DOCS = {
    "index": "bandit index: 'kl-ucb' (default here) or 'ucb' (then the fields below are ignored)",
    "q_map": "map of Q to [0, 1]: 'bounds' (a-priori interval from r_min, r_max, log S, gamma) or "
    "'state-range' (per state: [min, max] of Q over tried arms, widened by range_pad)",
    "klucb_c": "c of the budget log n(s) + c log log n(s) (Garivier & Cappe: 3 in theory, 0 in practice)",
    "r_min": "lower bound of the world's reward (q_map='bounds'; the grid: -1)",
    "r_max": "upper bound of the world's reward (q_map='bounds'; the grid: +1)",
    "range_pad": "q_map='state-range': widening of [min Q, max Q] on each side, in units of max - min",
}


@dataclass(frozen=True)
class KLUCBFields(AgentConfig):
    """The KL-UCB fields shared by `BBNKLUCBConfig` and `BBNNSKLUCBConfig` (a mixin)."""

    q_map: Literal["bounds", "state-range"] = "bounds"
    klucb_c: float = 0.0
    r_min: float = -1.0
    r_max: float = 1.0
    range_pad: float = 0.5

    FIELD_RANGES: ClassVar[dict[str, str]] = {
        "klucb_c": "[0, inf)",
        "r_min": "(-inf, inf)",
        "r_max": "(-inf, inf)",
        "range_pad": "[0, inf)",
    }

    def validate(self) -> None:
        super().validate()  # the BBN config next in the MRO
        check_choice("q_map", self.q_map, ("bounds", "state-range"))
        check_nonneg("klucb_c", self.klucb_c)
        check_nonneg("range_pad", self.range_pad)
        if not np.all(np.asarray(self.r_max) > np.asarray(self.r_min)):
            raise ValueError(f"`r_max` must be > `r_min`; got r_min={self.r_min}, r_max={self.r_max}")


@dataclass(frozen=True)
class BBNKLUCBConfig(KLUCBFields, BBNConfig):
    """BBN of eq. 5 with the KL-UCB index (paper defaults for gamma and C)."""

    index: str = "kl-ucb"

    FIELD_DOCS: ClassVar[dict[str, str]] = _KLUCB_DOCS


@dataclass(frozen=True)
class BBNNSKLUCBConfig(KLUCBFields, BBNNSConfig):
    """BBN-NS of eq. 6 with the KL-UCB index on the discounted count."""

    index: str = "kl-ucb"

    FIELD_DOCS: ClassVar[dict[str, str]] = _KLUCB_DOCS


def bind_index(
    config: BBNConfig,
    n_states: int,
    n_runs: int | None = None,
) -> Callable[[np.ndarray, np.ndarray, np.ndarray, float], np.ndarray]:
    """The index function of `config`: ``INDICES[config.index]``, with ``"kl-ucb"`` bound to
    the config's interval (`q_interval`) and KL-UCB fields when it has them.

    Per-run fields (`bbn.agents.base.run_values`; `n_runs` needed) bind ``(n_runs, 1)`` arrays:
    the interval of run i is `q_interval` of run i's own values."""
    fn = resolve_index(config.index)
    if config.index != "kl-ucb" or not isinstance(config, KLUCBFields):
        return fn
    reading = getattr(config, "reading", None)
    per_run = per_run_fields(config)
    lo: float | np.ndarray  # one interval, or one per run (n_runs, 1)
    hi: float | np.ndarray
    if not per_run:
        lo, hi = q_interval(
            config.gamma, n_states, config.r_min, config.r_max, reading=reading, delta=getattr(config, "delta", None)
        )
    else:
        if n_runs is None:
            raise ValueError(f"`{next(iter(per_run))}`: per-run values need the number of runs")
        keys = ("gamma", "r_min", "r_max", "delta")
        cols = [np.broadcast_to(np.asarray(getattr(config, k, np.nan), dtype=float), (n_runs,)) for k in keys]
        bounds = [
            q_interval(g, n_states, r0, r1, reading=reading, delta=None if np.isnan(d) else d)
            for g, r0, r1, d in zip(*(c.tolist() for c in cols))
        ]
        lo, hi = (np.array(b).reshape(n_runs, 1) for b in zip(*bounds))
    return functools.partial(
        klucb_q_index,
        q_low=lo,
        q_high=hi,
        c=run_values(config.klucb_c, n_runs or 1, 1),
        q_map=config.q_map,
        range_pad=run_values(config.range_pad, n_runs or 1, 1),
    )


class BBNKLUCBAgent(BBNAgent):
    """`BBNAgent` whose eq. 5 index is KL-UCB (`klucb_q_index`, bound by `bind_index`)."""

    def __init__(self, config: BBNKLUCBConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(config, n_runs, n_states, n_actions)
        self._index = bind_index(config, n_states, n_runs)


class BBNNSKLUCBAgent(BBNNSAgent):
    """`BBNNSAgent` whose eq. 6 index is KL-UCB on the discounted count."""

    def __init__(self, config: BBNNSKLUCBConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(config, n_runs, n_states, n_actions)
        self._index = bind_index(config, n_states, n_runs)
