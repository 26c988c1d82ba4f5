"""The cache of the small data steps: JSON results that carry the SHA-256 of their own content,
the config and engine hashes every result records, and the freshness check of a step's data."""

from __future__ import annotations

import hashlib
import os
import platform
import shlex
from dataclasses import asdict
from pathlib import Path
from typing import Any, cast

from .. import io


def step_config_hash(cfg: Any) -> str:
    return hashlib.sha256(io.canonical_json(asdict(cfg)).encode()).hexdigest()[:16]


def step_source_hash(cfg: Any) -> str:
    """The engine hash of a data step's result (`bbn.io.source_hash`): the module defining its config
    computes it (`steps` or `scaling`, with their import closure), with the agents it names."""
    from ..agents import implementations

    code = [o for a in getattr(cfg, "agents", ()) for o in implementations(a)]
    return io.source_hash([type(cfg).__module__], code)


def step_cached(side: Path, cfg: Any) -> dict[str, Any] | None:
    """The JSON result's content when it is intact (its recorded content hash matches) and records
    `cfg`'s hash and the current engine; else None (`bbn.io.verified`: a damaged file also gets a
    one-line warning)."""
    got = io.verified(None, side, {"config_hash": step_config_hash(cfg), "source_hash": step_source_hash(cfg)})
    return None if got is None else got[1]


def step_meta(cfg: Any, wall: float, **extra: Any) -> dict[str, Any]:
    return {
        "config": asdict(cfg),
        "config_hash": step_config_hash(cfg),
        "source_hash": step_source_hash(cfg),
        **io.provenance(),
        "wall_time_s": round(wall, 3),
        **extra,
    }


def machine_info() -> dict[str, Any]:
    return {
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "load_average": list(os.getloadavg()),
    }


def _is_fresh(name: str, data_dir: Path, quick: bool) -> bool:
    """Whether step `name`'s data exist in `data_dir` and match the current config and engine."""
    from ..engine.config import EXPERIMENTS, ExperimentConfig
    from ..engine.experiments import experiment_cached

    if name == "experiments":
        return all(
            experiment_cached(
                ExperimentConfig(cast(Any, n)).quick() if quick else ExperimentConfig(cast(Any, n)),
                data_dir,
                warn=False,
            )
            for n in EXPERIMENTS
        )  # cast: the settings' names, as plain strs
    if name == "sweeps":
        from ..analysis.sweep_files import sweep_cached
        from ..analysis.sweep_grid import default_sweeps

        return all(sweep_cached(sw, data_dir, warn=False) is not None for sw in default_sweeps(quick))
    if name == "stability":
        from ..analysis.stability import StabilityConfig, is_current

        return is_current(data_dir, StabilityConfig.quick() if quick else StabilityConfig())
    raise ValueError(f"`require` does not know how to check step {name!r}")


def require_fresh(name: str, data_dir: Path, quick: bool = False) -> None:
    """ValueError naming the command to run when step `name`'s data in `data_dir` are missing or
    stale (`bbn.pipeline.require` checks the step name first)."""
    if not _is_fresh(name, Path(data_dir), quick):
        flags = " --quick" if quick else ""
        raise ValueError(
            f"the `{name}` data in {data_dir} are missing or out of date: run "
            f"`python -m bbn data {name}{flags} --out {shlex.quote(str(data_dir))}` (or `make data`) first"
        )
