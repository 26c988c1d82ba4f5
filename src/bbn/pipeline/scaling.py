"""The scaling study as a data step: wall time per agent-step against the number of states,
timed (`bbn.engine.scaling`) and cached like every result, and its tables."""

from __future__ import annotations

import json
import os
import shlex
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import io
from .cache import machine_info, step_config_hash, step_meta, step_source_hash


@dataclass(frozen=True)
class ScalingConfig:
    """The scaling study: wall time per agent-step against the number of states (a timing).

    The timings are cached by this config and the engine's source like every result, so a
    rerun reuses them; ``--force`` measures them again.
    """

    sides: tuple[int, ...] = (5, 10, 20, 40, 70, 100, 200)
    """Grid sides: S = side**2 states."""
    runs: tuple[int, ...] = (1, 20)
    """Batch sizes timed."""
    repeats: int = 3
    """Timings per point (the figure shows each and their median)."""
    slot_max: tuple[tuple[int, int], ...] = ((1, 40_000), (20, 1_600))
    """(runs, largest S) of the successor-slot agents."""
    dense_max: tuple[tuple[int, int], ...] = ((1, 400), (20, 400))
    """(runs, largest S) of the dense BBN agent (its cost grows as S**2)."""
    bbn_steps: tuple[int, int, float, float] = (100, 1000, 4e6, 1.0)
    """`bbn.engine.scaling.StepRule` (min, max, work, power) of slot BBN."""
    zeta_steps: tuple[int, int, float, float] = (200, 200, float("inf"), 1.0)
    """StepRule of slot zeta-R-Max (its cost depends on how far it has learned: fixed steps)."""
    dense_steps: tuple[int, int, float, float] = (100, 1000, 4e7, 2.0)
    """StepRule of dense BBN."""
    world_seed: int = 0
    seed: int = 0

    @classmethod
    def quick(cls) -> "ScalingConfig":
        return cls(
            sides=(5, 8, 10),
            runs=(1, 3),
            repeats=2,
            slot_max=((1, 100), (3, 100)),
            dense_max=((1, 100), (3, 64)),
            bbn_steps=(50, 50, float("inf"), 1.0),
            zeta_steps=(50, 50, float("inf"), 1.0),
            dense_steps=(50, 50, float("inf"), 2.0),
        )

    def series(self):
        from ..engine.scaling import Series, StepRule

        return [
            Series("bbn (slot)", "bbn", dense=False, max_states=self.slot_max, steps=StepRule(*self.bbn_steps)),
            Series(
                "zeta-rmax (slot)", "zeta-rmax", dense=False, max_states=self.slot_max, steps=StepRule(*self.zeta_steps)
            ),
            Series("bbn (dense)", "bbn", dense=True, max_states=self.dense_max, steps=StepRule(*self.dense_steps)),
        ]


def run_scaling(
    cfg: ScalingConfig, out: Path, *, force: bool = False, progress: bool | None = None
) -> tuple[Path, bool]:
    """Time `cfg` (unless cached) and write ``out/scaling.npz`` with its fits and a JSON sidecar.

    Returns the path of the ``.npz`` and whether it was measured now.
    """
    from ..engine.scaling import loglog_slope, scaling_sweep

    npz, side = Path(out) / "scaling.npz", Path(out) / "scaling.json"
    if not force and io.verified(
        npz, side, {"config_hash": step_config_hash(cfg), "source_hash": step_source_hash(cfg)}
    ):
        return npz, False
    load_before = os.getloadavg()[0]
    t = scaling_sweep(
        cfg.sides,
        cfg.series(),
        cfg.runs,
        cfg.repeats,
        world_seed=cfg.world_seed,
        seed=cfg.seed,
        progress=bool(progress),
    )
    keys, fits = [], []
    for i, label in enumerate(t.series):
        for r, n in enumerate(cfg.runs):
            measured = np.isfinite(t.times[i, r]).all(axis=1)
            S, times = t.n_states[measured], t.times[i, r][measured]
            for scope, sl in (("all sizes", slice(None)), ("3 largest", slice(-3, None))):
                keys.append(f"{label}|{n}|{scope}")
                fits.append(loglog_slope(S[sl], times[sl]))
    arrays = {
        **t.arrays(),
        "fit_keys": np.array(keys),
        "fit_slope": np.array([f.slope for f in fits]),
        "fit_low": np.array([f.low for f in fits]),
        "fit_high": np.array([f.high for f in fits]),
    }
    machine = machine_info() | {"load_average_before": load_before}
    meta = json.loads(
        json.dumps(
            step_meta(
                cfg,
                t.wall_time_s,
                machine=machine,
                fits={k: asdict(f) for k, f in zip(keys, fits)},
                what="seconds per agent-step, times[series, runs, sizes, repeats]",
            ),
            default=str,
        )
    )
    io.write_result(npz, side, arrays, meta)
    return npz, True


def load_scaling(data_dir: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays and sidecar of the scaling study in `data_dir`."""
    npz, side = Path(data_dir) / "scaling.npz", Path(data_dir) / "scaling.json"
    try:
        return io.read_result(npz, side)
    except io.UnverifiedResult as exc:
        raise ValueError(
            f"{exc}: run `python -m bbn data scaling --out {shlex.quote(str(data_dir))}` (or `make data`)"
        ) from None


def scaling_tables(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """The scaling study as tables: median microseconds per agent-step, the same per 1,000 states,
    the log-log slopes, MB of agent arrays per run, and zeta-R-Max's diagnostics."""
    series, runs = [str(s) for s in arrays["series"]], [int(n) for n in arrays["runs"]]
    index = pd.Index(arrays["n_states"], name="states")
    cols = [(label, n) for label in series for n in runs]
    times, steps = arrays["times"], arrays["steps"]
    median = pd.DataFrame(
        {
            (label, n): 1e6 * np.median(times[i, r], axis=1)
            for i, label in enumerate(series)
            for r, n in enumerate(runs)
        },
        index=index,
    )
    memory = pd.DataFrame(
        {
            (label, n): np.where(steps[i, r] > 0, arrays["agent_bytes"][i, r] / 1e6 / n, np.nan)
            for i, label in enumerate(series)
            for r, n in enumerate(runs)
        },
        index=index,
    )
    for df in (median, memory):
        df.columns = pd.MultiIndex.from_tuples(cols, names=["series", "runs"])
    slopes = pd.DataFrame(
        [
            dict(zip(("series", "runs", "sizes"), str(k).split("|")), slope=s, low=lo, high=hi)
            for k, s, lo, hi in zip(arrays["fit_keys"], arrays["fit_slope"], arrays["fit_low"], arrays["fit_high"])
        ]
    )
    k = series.index("zeta-rmax (slot)")
    diagnostics = pd.DataFrame(
        {
            **{("sweeps/step", n): arrays["sweeps_per_step"][k, r] for r, n in enumerate(runs)},
            **{("states visited", n): arrays["states_visited"][k, r] for r, n in enumerate(runs)},
        },
        index=index,
    )
    return {
        "median_us": median.round(1),
        "us_per_1000_states": (median / (index.to_numpy()[:, None] / 1000)).round(2),
        "slopes": slopes.round(3),
        "memory_mb": memory.round(2),
        "diagnostics": diagnostics.round(2),
    }


def scaling_step(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # recorded; numpy's pool is set at its import
    cfg = ScalingConfig.quick() if quick else ScalingConfig()
    progress = sys.stderr.isatty() if progress is None else progress
    path, computed = run_scaling(cfg, data_dir, force=force, progress=progress)
    return f"{'wrote' if computed else 'up to date:'} {path}"
