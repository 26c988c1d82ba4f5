"""The cache of the small data steps: JSON results that carry the SHA-256 of their own content,
the config and engine hashes every result records, and the freshness check of a step's data."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shlex
from dataclasses import asdict
from pathlib import Path
from typing import Any

from .. import io


def step_config_hash(cfg: Any) -> str:
    return hashlib.sha256(io.canonical_json(asdict(cfg)).encode()).hexdigest()[:16]


def step_source_hash(cfg: Any) -> str:
    """The engine hash of a data step's result (`bbn.io.source_hash`): the module defining its config
    computes it (`steps` or `scaling`, with their import closure), with the agents it names."""
    from ..agents import implementations

    code = [o for a in getattr(cfg, "agents", ()) for o in implementations(a)]
    return io.source_hash([type(cfg).__module__], code)


def _content_hash(obj: dict[str, Any]) -> str:
    body = {k: v for k, v in obj.items() if k != "content_sha256"}
    return hashlib.sha256(io.canonical_json(body).encode()).hexdigest()


def _fresh(side: Path, cfg: Any) -> dict[str, Any] | None:
    """The JSON result's content when it is intact (its recorded content hash matches) and records
    `cfg`'s hash and the current engine; else None (a damaged file also gets a one-line warning)."""
    try:
        meta = json.loads(side.read_text())
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        io.warn(f"{side} is not readable JSON: recomputing it")
        return None
    if not isinstance(meta, dict) or meta.get("content_sha256") != _content_hash(meta):
        io.warn(f"{side} does not match its content hash (damaged or edited): recomputing it")
        return None
    if meta.get("config_hash") != step_config_hash(cfg) or meta.get("source_hash") != step_source_hash(cfg):
        return None
    return meta


def step_meta(cfg: Any, wall: float, **extra: Any) -> dict[str, Any]:
    return {"config": asdict(cfg), "config_hash": step_config_hash(cfg), "source_hash": step_source_hash(cfg),
            **io.provenance(), "wall_time_s": round(wall, 3),
            **extra}


def _write_json(path: Path, obj: dict[str, Any]) -> None:
    """Write a JSON result with the SHA-256 of its own content (checked by `_fresh` on reuse)."""
    obj = json.loads(json.dumps(obj, default=str))  # the values as they will be read back
    io.atomic_write_text(path, json.dumps({**obj, "content_sha256": _content_hash(obj)}, indent=2, sort_keys=True)
                         + "\n")


def machine_info() -> dict[str, Any]:
    return {"processor": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
            "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "load_average": list(os.getloadavg())}


def _is_fresh(name: str, data_dir: Path, quick: bool) -> bool:
    """Whether step `name`'s data exist in `data_dir` and match the current config and engine."""
    from ..engine.experiments import EXPERIMENTS, ExperimentConfig, _cached

    if name == "experiments":
        return all(_cached(ExperimentConfig(n).quick() if quick else ExperimentConfig(n), data_dir, warn=False)
                   for n in EXPERIMENTS)
    if name == "sweeps":
        from ..analysis.sweeps import _verified, default_sweeps

        return all(_verified(sw, data_dir, warn=False) is not None for sw in default_sweeps(quick))
    raise ValueError(f"`require` does not know how to check step {name!r}")


def require_fresh(name: str, data_dir: Path, quick: bool = False) -> None:
    """ValueError naming the command to run when step `name`'s data in `data_dir` are missing or
    stale (`bbn.pipeline.require` checks the step name first)."""
    if not _is_fresh(name, Path(data_dir), quick):
        flags = " --quick" if quick else ""
        raise ValueError(f"the `{name}` data in {data_dir} are missing or out of date: run "
                         f"`python -m bbn data {name}{flags} --out {shlex.quote(str(data_dir))}` (or `make data`) first")
