"""What every agent shares: configs, their checks, and the batched count model.

The agent protocol itself (what the run loop may call) is `bbn.agents.protocol.Agent`.

Array layout (every agent, every array): a leading run axis ``R``, then states
``S`` and actions ``A``; next-state axes last.  ``n_sas (R, S, A, S)``,
``n_sa (R, S, A)``, ``p_hat (R, S, A, S)``, ``r_hat (R, S, A)``.  Per step the
run loop passes ``s, a, r, s_next`` as ``(R,)`` arrays.

Internally, rows are addressed by a flat pair index ``f = (run * S + s) * A + a``
into ``(R*S*A, ...)`` views: one integer array instead of three fancy indices
keeps the per-step cost low.
"""

from __future__ import annotations

import functools
import math
import typing
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Literal, cast

import numpy as np

from ..world import kernels
from ..world.slots import first_occurrence
from ..world.ties import TIE_TOL
from .protocol import Agent

__all__ = [
    "AgentConfig",
    "CountModel",
    "ConfigTypeError",
    "describe_config",
    "field_ranges",
    "parse_range",
    "per_run_fields",
    "check_run_lengths",
    "run_values",
    "field_docs",
]


class ConfigTypeError(TypeError, ValueError):
    """A config field of the wrong type (both a TypeError and a ValueError, so every
    ``except ValueError`` that reports bad input reports it too)."""


def parse_range(text: str) -> tuple[float, float, bool, bool]:
    """``"(0, 1]"`` -> ``(0.0, 1.0, False, True)``: bounds and whether each is included.

    >>> parse_range("[0, inf)")
    (0.0, inf, True, False)
    """
    text = text.strip()
    lo, hi = (float(x) for x in text[1:-1].split(","))
    return lo, hi, text[0] == "[", text[-1] == "]"


def field_ranges(cls: type) -> dict[str, str]:
    """The documented range of each numeric field: the ``FIELD_RANGES`` of `cls` and of its
    bases (a subclass entry wins)."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        out.update(vars(klass).get("FIELD_RANGES", {}))
    return out


@functools.lru_cache(maxsize=None)
def field_hints(cls: type) -> tuple[dict[str, Any], dict[str, str]]:
    return typing.get_type_hints(cls), field_ranges(cls)


def _check_field(name: str, kind: Any, value: Any, interval: str | None) -> None:
    """Generic check of one field from its annotation and documented range (one line, naming it)."""
    args = typing.get_args(kind)
    if type(None) in args and len(args) == 2:  # Optional[X]: None, or a valid X
        if value is None:
            return
        kind = next(a for a in args if a is not type(None))
    origin = typing.get_origin(kind)
    if origin is Literal:
        if value not in typing.get_args(kind):
            raise ValueError(f"`{name}` must be one of {', '.join(map(str, typing.get_args(kind)))}; got {value!r}")
        return
    if kind is str:
        if not isinstance(value, str):
            raise ConfigTypeError(f"`{name}` must be a string; got {value!r} ({type(value).__name__})")
        return
    if kind is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise ConfigTypeError(f"`{name}` must be true or false; got {value!r}")
        return
    if kind not in (int, float):
        return
    if isinstance(value, (tuple, list, np.ndarray)):  # one value per run
        for j, v in enumerate(_run_array(name, kind, value)):
            _check_number(name, kind, v.item(), interval, f" (run {j})")
        return
    _check_number(name, kind, value, interval)


def _run_array(name: str, kind: type, value: Any) -> np.ndarray:
    """A per-run value as a 1-D array of `kind` (ConfigTypeError/ValueError naming the field)."""
    try:
        arr = np.asarray(value)
    except ValueError:  # ragged nesting
        raise ConfigTypeError(f"`{name}` must be a number or a 1-D array of numbers (one per run)") from None
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(
            f"`{name}` must be a number or a non-empty 1-D array (one value per run); got shape {arr.shape}"
        )
    allowed = "iu" if kind is int else "iuf"
    if arr.dtype.kind not in allowed:
        what = "integers" if kind is int else "numbers"
        raise ConfigTypeError(f"`{name}` must be an array of {what} (one per run); got dtype {arr.dtype}")
    return arr


def _check_number(name: str, kind: Any, value: Any, interval: str | None, where: str = "") -> None:
    """One number of a numeric field: its type, finiteness and documented range."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigTypeError(f"`{name}` must be a number ({kind.__name__}); got {value!r} ({type(value).__name__})")
    if kind is int and not isinstance(value, (int, np.integer)):
        raise ConfigTypeError(f"`{name}` must be an integer; got {value!r}")
    if kind is int:
        x: float | int = int(value)  # exact: an integer is finite, however large
    else:
        try:
            x = float(value)
        except OverflowError:  # an int beyond the float range
            x = math.inf
        if not math.isfinite(x):
            raise ValueError(f"`{name}` must be finite; got {_short(value)}{where}")
    if interval is not None:
        lo, hi, lo_in, hi_in = parse_range(interval)
        if not ((x >= lo if lo_in else x > lo) and (x <= hi if hi_in else x < hi)):
            raise ValueError(f"`{name}` must be in {interval}; got {_short(value)}{where}")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


@dataclass(frozen=True)
class AgentConfig:
    """Base of every agent config (frozen; defaults are the paper's values or documented choices).

    Every field is checked generically at construction, from its annotation and its
    documented range in ``FIELD_RANGES`` (interval notation, e.g. ``"(0, 1)"``, ``"[0, inf)"``;
    collected along the bases by `field_ranges`): a ``float`` or ``int`` field must be a
    real number of that type (an ``int`` field an integer), finite and in its range; a
    ``str`` field a string and a ``Literal`` field one of its values.  A subclass then adds
    its cross-field checks in `validate`.

    Per-run values: a numeric field may instead hold one value per run (a 1-D tuple, list or
    array; every element is checked as above).  It is stored as a tuple of Python numbers, so
    the config stays hashable and its `asdict` JSON-ready; the agent broadcasts it over its run
    axis (`run_values`), so run ``i`` of a batch with values ``p_i`` is bit-identical to run
    ``i`` computed alone with the scalar ``p_i``.  Its length is checked against the number of
    runs when an agent is built (`check_run_lengths`).
    """

    tie_tol: float = TIE_TOL

    FIELD_DOCS: ClassVar[dict[str, str]] = {
        "tie_tol": "relative tolerance of the agent's decisions: values within tie_tol * (1 + |max|) of the "
        "best are tied, then broken by the run's uniform draws (acting) or by the lowest index (planning); "
        "0: exact ties, so that rounding in the last bits, which differs between CPUs, decides them",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"tie_tol": "[0, 1e-3]"}
    #: Numeric fields that take a single number only (no per-run values).
    SCALAR_FIELDS: ClassVar[tuple[str, ...]] = ("tie_tol",)

    def validate(self) -> None:  # overridden for checks the field metadata cannot express
        """Raise ValueError naming the offending field."""

    def __post_init__(self) -> None:
        hints, ranges = field_hints(cast(type, type(self)))  # cast: mypy takes a dataclass for unhashable
        for f in fields(self):
            value = getattr(self, f.name)
            _check_field(f.name, hints.get(f.name), value, ranges.get(f.name))
            kind = numeric_kind(hints.get(f.name))
            if f.name in self.SCALAR_FIELDS and isinstance(value, (tuple, list, np.ndarray)):
                raise ValueError(f"`{f.name}` must be a single number (per-run values are not supported)")
            if kind is not None and isinstance(value, (tuple, list, np.ndarray)):
                object.__setattr__(self, f.name, tuple(kind(v) for v in np.asarray(value).tolist()))
        self.validate()


def numeric_kind(hint: Any) -> type | None:
    """``int`` or ``float`` for a numeric field (``Optional`` included), else None."""
    args = typing.get_args(hint)
    if type(None) in args and len(args) == 2:
        hint = next(a for a in args if a is not type(None))
    return hint if hint in (int, float) else None


def per_run_fields(config: AgentConfig) -> dict[str, tuple[Any, ...]]:
    """The numeric fields of `config` that hold one value per run (name -> values)."""
    hints, _ = field_hints(cast(type, type(config)))
    return {
        f.name: getattr(config, f.name)
        for f in fields(config)
        if numeric_kind(hints.get(f.name)) is not None and isinstance(getattr(config, f.name), tuple)
    }


def check_run_lengths(config: AgentConfig, n_runs: int, unsupported: tuple[str, ...] = ()) -> None:
    """ValueError naming the field when a per-run field does not hold exactly `n_runs` values,
    or when the agent cannot take per-run values of it (`unsupported`)."""
    for name, values in per_run_fields(config).items():
        if name in unsupported:
            raise ValueError(
                f"`{name}` must be a single number for this agent (per-run values are not "
                f"supported); got {len(values)} values"
            )
        if len(values) != n_runs:
            raise ValueError(f"`{name}` must hold one value per run ({n_runs}); got {len(values)}")


def run_values(value: Any, n_runs: int, trailing: int = 0) -> Any:
    """A numeric field as the batched arrays use it: a scalar unchanged, per-run values as an
    array of shape ``(n_runs,) + (1,) * trailing`` (broadcasting keeps every element's bits)."""
    if not isinstance(value, tuple):
        return value
    arr = np.asarray(value)
    if arr.shape != (n_runs,):
        raise ValueError(f"per-run values must hold one value per run ({n_runs}); got {arr.size}")
    return arr.reshape((n_runs,) + (1,) * trailing)


def check_open_unit(name: str, value: Any) -> None:
    bad = [v for v in np.ravel(value) if not 0.0 < v < 1.0]
    if bad:
        raise ValueError(f"`{name}` must be in (0, 1); got {bad[0]}")


def check_nonneg(name: str, value: Any) -> None:
    bad = [v for v in np.ravel(value) if not v >= 0.0]
    if bad:
        raise ValueError(f"`{name}` must be >= 0; got {bad[0]}")


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"`{name}` must be one of {', '.join(choices)}; got {value!r}")


def field_docs(cls: type) -> dict[str, str]:
    """The one-line meaning of each field: the ``FIELD_DOCS`` of `cls` and of its bases (a
    subclass entry wins), so a subclass documents only the fields it adds or redefines."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        out.update(vars(klass).get("FIELD_DOCS", {}))
    return out


def describe_config(cls: type[AgentConfig]) -> list[tuple[str, str, Any, str]]:
    """(name, type, default, one-line meaning) of each field, from `field_docs`."""
    docs = field_docs(cls)
    return [(f.name, str(f.type), f.default, docs.get(f.name, "")) for f in fields(cls)]


class CountModel(Agent):
    """Batched empirical model of transitions and rewards, in either layout: the `Agent` base of
    the model-based agents, which provides `learned_model` and `changed_rows` (a model-free
    agent subclasses `bbn.agents.protocol.Agent` directly).

    The next-state axis of the model has K entries, the *slots* of the pair's state.  Slot
    layout (``succ`` the (S, K) successor table of a `bbn.world.slots.SlotWorld`): slot ``k``
    of state ``s`` is the state ``succ[s, k]``, and a state repeated in a row is padding (its
    first occurrence is its slot).  Dense layout (``succ=None``), the special case: K = S and
    slot ``k`` is state ``k`` (every row of ``succ`` would be ``0..S-1``, so it is not stored).

    ``n_sas (R, S, A, K)`` counts the arrivals in each slot,
    ``n_sa (R, S, A)``, ``sum_r (R, S, A)``.  ``p_hat[r, s, a]`` is ``n_sas[r, s, a] / n_sa``
    once the pair was tried and, before, uniform over the pair's real slots (dense: over the S
    states, the convention the L1 transition error uses for unvisited pairs).  ``r_hat`` is
    the mean arrival reward (0 before).  The layout's Bellman expectation is `expectation`
    (all pairs) and `successor_values` (the visited ones).
    """

    def __init__(self, n_runs: int, n_states: int, n_actions: int, succ: np.ndarray | None = None) -> None:
        Agent.__init__(self, n_runs, n_states, n_actions)
        R, S, A = self.n_runs, self.n_states, self.n_actions
        self.succ = None if succ is None else successor_table(succ, S)
        K = S if succ is None else cast(np.ndarray, self.succ).shape[1]
        self.n_slots = K
        self.n_sas = np.zeros((R, S, A, K))
        self.n_sa = np.zeros((R, S, A))
        self.sum_r = np.zeros((R, S, A))
        self.p_hat = (
            np.full((R, S, A, S), 1.0 / S) if succ is None else _uniform_over_slots(cast(np.ndarray, self.succ), R, A)
        )
        self.r_hat = np.zeros((R, S, A))
        self.internal_reward = np.zeros(R)
        self.last_slot = np.zeros(R, dtype=np.intp)  # the slot of each run's last arrival
        self._row0 = np.arange(R) * S  # flat (run, s) offset / S
        self._runs = np.arange(R)
        # flat views (no copies)
        self._n_sas_f = self.n_sas.reshape(R * S * A, K)
        self._n_sa_f = self.n_sa.reshape(-1)
        self._sum_r_f = self.sum_r.reshape(-1)
        self._p_hat_f = self.p_hat.reshape(R * S * A, K)
        self._r_hat_f = self.r_hat.reshape(-1)
        self.changed_rows = np.zeros(R, dtype=np.intp)

    def pair_index(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Flat index ``(run * S + s) * A + a`` of each run's pair."""
        return (self._row0 + s) * self.n_actions + a

    def slot_of(self, s: np.ndarray, s_next: np.ndarray) -> np.ndarray:
        """The slot of ``s_next`` among the successors of ``s``, per run (R,): ``s_next`` itself
        in the dense layout, its first occurrence in ``succ[s]`` in the slot layout."""
        if self.succ is None:
            return s_next
        return np.argmax(self.succ[s] == s_next[:, None], axis=1)

    def observe(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray) -> np.ndarray:
        """Count one transition per run; returns the flat pair index ``f`` (R,) (the slot of the
        arrival is left in ``last_slot``)."""
        f = (self._row0 + s) * self.n_actions + a  # pair_index, inlined: the per-step path
        k = s_next if self.succ is None else self.slot_of(s, s_next)
        self._n_sas_f[f, k] += 1.0  # one row per run: indices are distinct
        n = self._n_sa_f[f] + 1.0
        self._n_sa_f[f] = n
        self._sum_r_f[f] += r
        self._p_hat_f[f] = self._n_sas_f[f] / n[:, None]
        self._r_hat_f[f] = self._sum_r_f[f] / n
        self.changed_rows = f
        self.last_slot = k
        return f

    def expectation(self, model: np.ndarray, V: np.ndarray) -> np.ndarray:
        """``sum_k model[r, s, a, k] * V[r, succ[s, k]]`` -> (R, S, A) for a model (R, S, A, K) in
        this layout and values ``V (R, S)``; dense: one matrix-vector product per run."""
        R, S, A = self.n_runs, self.n_states, self.n_actions
        if self.succ is None:
            return kernels.matvec(model.reshape(R, S * A, S), V[:, :, None]).reshape(R, S, A)
        return np.einsum("rsak,rsk->rsa", model, V[:, self.succ])

    def successor_values(self, V: np.ndarray, f: np.ndarray) -> np.ndarray:
        """``V[r, succ[s, k]]`` (R, K) of each run's pair ``f = (run * S + s) * A + a`` (dense: ``V``)."""
        if self.succ is None:
            return V
        s = (f // self.n_actions) % self.n_states
        return V[self._runs[:, None], self.succ[s]]

    def learned_model(self) -> tuple[np.ndarray, np.ndarray]:
        """``(p_hat (R,S,A,K), r_hat (R,S,A))``: the agent's learned model (views).

        After `update`, only the rows ``changed_rows`` (flat pair indices) differ."""
        return self.p_hat, self.r_hat


def successor_table(succ: np.ndarray, S: int | None = None) -> np.ndarray:
    """`succ` as an (S, K) intp array of states (TypeError naming it otherwise)."""
    if np.ndim(succ) != 2 or (S is not None and np.shape(succ)[0] != S):
        raise TypeError(
            "`succ` must be the (S, K) successor table of a bbn.world.slots.SlotWorld "
            "(slot agents run on slot worlds; dense worlds use bbn.agents)"
        )
    return np.asarray(succ, dtype=np.intp)


def _uniform_over_slots(succ: np.ndarray, R: int, A: int) -> np.ndarray:
    """(R, S, A, K) p_hat of untried pairs: uniform over each row's real (non-padding) slots."""
    S, K = succ.shape
    first = first_occurrence(succ)
    uniform = first / first.sum(axis=1, keepdims=True)  # (S, K)
    return np.broadcast_to(uniform[None, :, None, :], (R, S, A, K)).copy()
