"""The committed data are what the code computes: a full regeneration, by the stated rule.

Recomputes the three experiments at their full size (20 runs x 3000 steps, all agents; about a
minute on 2 cores) into a temporary folder and compares every array with the committed
``data/<experiment>.npz`` and its world file by the rule of `bbn.report.compare`: the
platform-independent arrays (rewards, steps, names, run indices) bit for bit, those derived from
linear solves or transcendental functions (policy value error, internal reward, the world's
probabilities and the L1 error) within its tolerance.  So it passes on any machine whose
decisions are those of the machine that made the data, not only on that machine.  Another
CPU's BLAS kernels can be tried on one machine, e.g. on a machine whose OpenBLAS chose SkylakeX:
``OPENBLAS_CORETYPE=Haswell pytest tests/test_regeneration.py`` (the rounding of the solves then
changes in the last bits, as on another CPU).

The sidecar's array hash covers the bits of every array, the tolerant ones too, so it is
compared only when every array came out bit-identical (as on the machine that made the data).
A hash over the exact arrays alone would say nothing more than their bit-for-bit comparison
above; instead the committed pair itself is checked: its arrays reproduce its own hash
(`bbn.io.read_result`), so what was compared is what was committed.
"""

import json

import pytest

from bbn import io
from bbn.engine.config import EXPERIMENTS, ExperimentConfig
from bbn.engine.experiments import data_paths, run, world_path
from bbn.report.compare import compare_npz, file_verdict

pytestmark = pytest.mark.slow  # about a minute: not in the quick selection (`make test QUICK=1`)


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_committed_data_regenerate_by_the_stated_rule(name, tmp_path):
    committed, side = data_paths(name, io.paths().data)
    if not committed.is_file():
        pytest.skip(f"no committed data/{name}.npz yet (run `make figures`)")
    meta = json.loads(side.read_text())
    cfg = ExperimentConfig(name)
    assert meta["config_hash"] == cfg.hash(), "committed data were made with another config: rerun make figures"
    assert meta["source_hash"] == cfg.source_hash(), "the engine changed since the data were made: rerun make figures"
    io.read_result(committed, side)  # the committed arrays reproduce their sidecar's hash (raises otherwise)
    path, computed = run(cfg, tmp_path, progress=False)
    assert computed
    verdicts = {}
    for old, new in ((committed, path), (world_path(name, io.paths().data), world_path(name, tmp_path))):
        verdicts[old.name] = compare_npz(old, new, old.name)
        status, text = file_verdict(verdicts[old.name])
        assert status != "differs", f"{old.name}: {text}"
    assert {v.name for v in verdicts[committed.name]} >= {
        "reward_ext",
        "reward_int",
        "transition_error_l1",
        "policy_value_error",
    }
    if all(v.status == "identical" for vs in verdicts.values() for v in vs):  # the same bits: the same hash
        new_meta = json.loads(path.with_suffix(".json").read_text())
        assert meta[io.ARRAYS_HASH_KEY] == new_meta[io.ARRAYS_HASH_KEY]
