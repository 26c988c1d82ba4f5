"""Agents, batched over runs, behind one protocol (`bbn.agents.protocol.Agent`).

Every agent is built as ``cls(config, n_runs, n_states, n_actions)`` and subclasses `Agent`:
``act(s, u, t)``, ``update(s, a, r, s_next, t)``, and the declared optional capabilities
(learned model, internal reward, uniforms per step, per-run generators, ...).
`bbn.agents.testing.check_agent` checks an agent against the protocol.

A new agent is one module plus one `register` line in it: every module of this package is
imported when the package loads (`discover`), and so is every entry point of the group
``bbn.agents`` (`ENTRY_POINT_GROUP`) that an installed package declares, so nothing lists them.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import pkgutil
from dataclasses import dataclass, fields
from typing import Any, Callable, cast

from .base import AgentConfig, CountModel, describe_config
from .bbn import INDICES, BBNAgent, BBNConfig, BBNNSAgent, BBNNSConfig, register_index
from .klucb_agents import BBNKLUCBAgent, BBNKLUCBConfig, BBNNSKLUCBAgent, BBNNSKLUCBConfig
from .planning import BEBAgent, EpsilonGreedyAgent, RMaxAgent, ZetaEBAgent, ZetaRMaxAgent
from .planning_config import BEBConfig, EpsilonGreedyConfig, RMaxConfig, ZetaEBConfig, ZetaRMaxConfig
from .protocol import Agent

__all__ = [
    "AgentSpec",
    "REGISTRY",
    "PAPER_AGENTS",
    "ALL_AGENTS",
    "register",
    "make_config",
    "make_agent",
    "implementations",
    "describe_config",
    "register_index",
    "INDICES",
    "Agent",
    "AgentConfig",
    "CountModel",
    "CONVENTIONS",
    "convention_overrides",
    "discover",
    "ENTRY_POINT_GROUP",
]


@dataclass(frozen=True)
class AgentSpec:
    """A registered agent: its config class and its implementation, with a one-line summary."""

    config_cls: type[AgentConfig]
    agent_cls: type[Agent]
    summary: str
    defaults: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if not (isinstance(self.agent_cls, type) and issubclass(self.agent_cls, Agent)):
            raise TypeError(f"`agent_cls` must subclass bbn.agents.Agent (the protocol); got {self.agent_cls!r}")

    def config(self, **overrides: Any) -> AgentConfig:
        return self.config_cls(**{**dict(self.defaults), **overrides})


REGISTRY: dict[str, AgentSpec] = {}


def register(name: str, spec: AgentSpec) -> None:
    """Add an agent under `name` (one line per agent)."""
    REGISTRY[name] = spec


register("bbn", AgentSpec(BBNConfig, BBNAgent, "Bellmanian Bandit Network, UCB of eq. 5"))
register("bbn-ns", AgentSpec(BBNNSConfig, BBNNSAgent, "BBN for non-stationary worlds, eq. 6"))
register("zeta-rmax", AgentSpec(ZetaRMaxConfig, ZetaRMaxAgent, "zeta-R-Max of Lopes et al. 2012, eq. 4"))
register("zeta-eb", AgentSpec(ZetaEBConfig, ZetaEBAgent, "zeta-EB of Lopes et al. 2012"))
register("epsilon-greedy", AgentSpec(EpsilonGreedyConfig, EpsilonGreedyAgent, "model-based epsilon-greedy"))
register("rmax", AgentSpec(RMaxConfig, RMaxAgent, "R-Max, eq. 3 (Brafman & Tennenholtz 2002)"))
register("beb", AgentSpec(BEBConfig, BEBAgent, "Bayesian exploration bonus (Kolter & Ng 2009)"))
register(
    "bbn-klucb",
    AgentSpec(BBNKLUCBConfig, BBNKLUCBAgent, "BBN with the KL-UCB index (section 6)", defaults=(("index", "kl-ucb"),)),
)
register(
    "bbn-ns-klucb",
    AgentSpec(
        BBNNSKLUCBConfig, BBNNSKLUCBAgent, "BBN-NS, eq. 6 with the KL-UCB index", defaults=(("index", "kl-ucb"),)
    ),
)

#: The four agents of the paper's figures.
PAPER_AGENTS = ("bbn", "zeta-rmax", "zeta-eb", "epsilon-greedy")
#: Everything the experiments run by default.
ALL_AGENTS = ("bbn", "bbn-ns", "zeta-rmax", "zeta-eb", "epsilon-greedy", "rmax", "beb")


def _spec(name: str) -> AgentSpec:
    if name not in REGISTRY:
        raise ValueError(f"`agent` must be one of {', '.join(REGISTRY)}; got {name!r}")
    return REGISTRY[name]


def make_config(name: str, **overrides: Any) -> AgentConfig:
    """The config of agent `name` with `overrides` (unknown keys raise ValueError naming them)."""
    spec = _spec(name)
    known = {f.name for f in fields(spec.config_cls)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"`{name}.{unknown[0]}` is not a parameter of {name} (known: {', '.join(sorted(known))})")
    try:
        config = spec.config(**overrides)
        spec.agent_cls.check_config(config)  # names resolved now, not at import (e.g. `index`)
    except ValueError as exc:  # ConfigTypeError included (it is both a TypeError and a ValueError)
        raise type(exc)(f"agent {name}: {exc}") from None
    return config


def implementations(name: str, config: AgentConfig | None = None) -> tuple[Any, ...]:
    """The code agent `name` runs with `config` (default: its own): its agent and config classes
    and the bandit index its config names (``config.index``, a key of `INDICES`), wherever they
    were registered from; the engine hash covers their modules (`bbn.io.source_hash`)."""
    spec = _spec(name)
    cfg = spec.config() if config is None else config
    index = getattr(cfg, "index", None)
    return (spec.agent_cls, spec.config_cls) + (
        (INDICES[index],) if isinstance(index, str) and index in INDICES else ()
    )


def make_agent(name: str, config: AgentConfig | None, n_runs: int, n_states: int, n_actions: int):
    """Build agent `name` for `n_runs` runs (its default config when `config` is None)."""
    spec = _spec(name)
    cfg = spec.config() if config is None else config
    # a registered agent takes its config first, unlike the protocol's constructor
    return cast(Callable[..., Agent], spec.agent_cls)(cfg, n_runs, n_states, n_actions)


#: Named convention profiles: agent -> {field: value}, applied under explicit overrides.
#: "default" keeps every agent's defaults.  "re23" sets every convention in which the code of
#: the independent replication (Chartouny, Nadal & Khamassi, ReScience C, "Re23") differs from
#: the defaults: value iteration to 1e-3 warm-started, untried pairs at their start value,
#: zeta from before the visit, R-Max's m = 12 in the noisy cells, BEB's informative Dirichlet
#: prior of total weight 2 and planning on a posterior draw (paper/interpretation.md, X1-X6).
#: Parameters (alpha, beta, m, epsilon) are not conventions and are not set here.
_RE23_PLANNING = (("planner", "value-iteration"), ("vi_tol", 1e-3), ("untried", "start-value"))
CONVENTIONS: dict[str, dict[str, dict[str, Any]]] = {
    "default": {},
    "re23": {
        "zeta-rmax": dict(_RE23_PLANNING, zeta_timing="previous"),
        "zeta-eb": dict(_RE23_PLANNING, zeta_timing="previous"),
        "rmax": dict(_RE23_PLANNING, m_noisy=12.0, noisy_cells=(1, 3, 11, 13)),
        "beb": dict(_RE23_PLANNING, prior_count=2.0, prior_shape="informative", model="posterior-draw"),
        "epsilon-greedy": dict(_RE23_PLANNING),
    },
}


def convention_overrides(profile: str, name: str) -> dict[str, Any]:
    """The fields profile `profile` (a key of `CONVENTIONS`) sets for agent `name` ({} if none)."""
    if profile not in CONVENTIONS:
        raise ValueError(f"`conventions` must be one of {', '.join(CONVENTIONS)}; got {profile!r}")
    return dict(CONVENTIONS[profile].get(name, {}))


# --- discovery ------------------------------------------------------------------------------------
#: The entry-point group through which a package outside `bbn` adds agents or indices: its value
#: names a module that registers them when imported, or a function of no arguments that does.
ENTRY_POINT_GROUP = "bbn.agents"


#: Modules of this package that register nothing and are imported only when used (none at present;
#: the compiled kernels live in `bbn.world.compiled`, loaded on first use by `bbn.world.kernels.compiled`).
NOT_DISCOVERED: tuple[str, ...] = ()


def discover() -> list[str]:
    """Import every module of this package and load every ``bbn.agents`` entry point, so that the
    `register` and `register_index` lines they hold run; returns what was loaded, in order.

    Runs once when the package is imported (below); a second call imports nothing new (Python
    keeps imported modules) and only runs again the entry points that name a function.  The
    modules are imported in name order (those whose name starts with ``_``, and `NOT_DISCOVERED`, are skipped); an
    entry point that fails to load raises ImportError naming it (a half-registered extension
    would otherwise fail later, far from its cause).
    """
    loaded = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        name = f"{__name__}.{info.name}"
        if not info.name.startswith("_") and info.name not in NOT_DISCOVERED:
            importlib.import_module(name)
            loaded.append(name)
    for ep in sorted(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        try:
            obj = ep.load()
            if callable(obj):
                obj()
        except Exception as exc:
            raise ImportError(
                f"entry point {ep.name!r} = {ep.value!r} of group {ENTRY_POINT_GROUP} failed to "
                f"load: {type(exc).__name__}: {exc}"
            ) from exc
        loaded.append(ep.value)
    return loaded


discover()  # last: the modules it imports may use every name above (`from bbn.agents import register`)
