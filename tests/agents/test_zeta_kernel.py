"""The zeta agents' compiled update (`bbn.world.compiled.zeta_update`) is the equation
`bbn.agents.equations.zeta_from_counts`: at every step of zeta-R-Max and zeta-EB runs (one k for all
runs, and one k per run), the visited pairs' zeta agrees with the numpy equation to a relative 1e-13
(the two differ only where numpy's logarithm and the C library's differ in the last bit)."""

from __future__ import annotations

import numpy as np
import pytest

from bbn.agents import make_config
from bbn.agents.equations import zeta_from_counts
from bbn.agents.planning import ZetaEBAgent, ZetaRMaxAgent
from bbn.engine.runner import RunSpec, run_experiment


@pytest.mark.parametrize("name", ["zeta-rmax", "zeta-eb"])
@pytest.mark.parametrize("k", [None, (3, 6, 10)], ids=["one-k", "k-per-run"])
def test_compiled_zeta_is_the_equation(name, k, monkeypatch):
    cls = {"zeta-rmax": ZetaRMaxAgent, "zeta-eb": ZetaEBAgent}[name]
    original = cls._after_observe
    seen = {"steps": 0, "exact": 0, "values": 0}

    def checked(self, f, s_next):
        original(self, f, s_next)
        ks = np.broadcast_to(np.asarray(self._k), (self.n_runs,))
        window = self.recent[f]
        hits = (window[:, :, None] == np.arange(self.n_states)) & (np.arange(window.shape[1]) < ks[:, None])[:, :, None]
        cfg = self.config
        per_run = {
            n: np.broadcast_to(np.asarray(getattr(cfg, n), dtype=float), (self.n_runs,))
            for n in ("alpha", "prior", "zeta_initial", "zeta_floor")
        }
        want = zeta_from_counts(
            self._n_sas_f[f],
            hits.sum(axis=1),
            k=ks,
            alpha=per_run["alpha"],
            prior=per_run["prior"][:, None],
            initial=per_run["zeta_initial"],
            floor=per_run["zeta_floor"],
        )
        np.testing.assert_allclose(self.internal_reward, want, rtol=1e-13, atol=0)
        seen["steps"] += 1
        seen["exact"] += int((self.internal_reward == want).sum())
        seen["values"] += want.size

    monkeypatch.setattr(cls, "_after_observe", checked)
    config = make_config(name) if k is None else make_config(name, k=k)
    run_experiment([(name, config)], RunSpec(n_runs=3, n_steps=400, seed=2, progress=False, measure=False))
    assert seen["steps"] == 400
    assert seen["exact"] >= 0.95 * seen["values"]  # numpy's operations in numpy's order: nearly all bits equal
