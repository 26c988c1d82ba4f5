"""The committed data are what the code computes: a full regeneration, bit for bit.

Recomputes the three experiments at their full size (20 runs x 3000 steps, all
agents; about a minute on the 2-core reference machine) into a temporary folder and
compares every array with the committed ``data/<experiment>.npz`` (and the content
hash of the arrays recorded in the two sidecars, which must then agree too).
"""

import json

import numpy as np
import pytest

from bbn import io
from bbn.engine.experiments import EXPERIMENTS, ExperimentConfig, run

pytestmark = pytest.mark.slow  # about a minute: not in the quick selection (`make test QUICK=1`)


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_committed_data_regenerate_bit_for_bit(name, tmp_path):
    committed = io.DATA_DIR / f"{name}.npz"
    if not committed.is_file():
        pytest.skip(f"no committed data/{name}.npz yet (run `make figures`)")
    meta = json.loads((io.DATA_DIR / f"{name}.json").read_text())
    cfg = ExperimentConfig(name)
    assert meta["config_hash"] == cfg.hash(), "committed data were made with another config: rerun make figures"
    assert meta["source_hash"] == io.source_hash(), "the engine changed since the data were made: rerun make figures"
    path, computed = run(cfg, tmp_path, progress=False)
    assert computed
    with np.load(committed) as old, np.load(path) as new:
        assert sorted(old.files) == sorted(new.files)
        for key in old.files:
            assert np.array_equal(old[key], new[key]), f"{name}: array {key} differs"
    new_meta = json.loads(path.with_suffix(".json").read_text())
    assert meta.get(io.ARRAYS_HASH_KEY) == new_meta[io.ARRAYS_HASH_KEY], "committed sidecar lacks or differs in its array hash"
