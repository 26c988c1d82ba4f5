"""The data steps (`bbn.pipeline`, ``python -m bbn data``): caching, errors, the manifest."""

import json
from dataclasses import asdict

import pytest

from bbn import cli, pipeline


def test_unknown_step_is_one_line_naming_the_parameter(tmp_path, capsys):
    assert cli.main(["data", "nope", "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "`STEP`" in err and "nope" in err
    assert not (tmp_path / "d").exists() or not any((tmp_path / "d").iterdir())


@pytest.mark.parametrize("args", [["--jobs", "0"], ["--out", ""]])
def test_bad_options_are_one_line(args, capsys):
    assert cli.main(["data", "census", *args]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_require_names_the_command_when_data_are_missing(tmp_path):
    with pytest.raises(ValueError, match=r"python -m bbn data sweeps --quick"):
        pipeline.require("sweeps", tmp_path, quick=True)


def test_census_and_scaling_are_cached_by_config_and_engine(tmp_path, capsys):
    d = tmp_path / "data"
    assert cli.main(["data", "census", "scaling", "--quick", "--out", str(d), "--quiet"]) == 0
    first = capsys.readouterr().out
    assert first.count("wrote") == 2
    census = json.loads((d / "world_census.json").read_text())
    assert census["n_worlds"] == 200 and 0 <= census["n_on_path"] <= 200 and census["config_hash"]
    manifest = (d / pipeline.MANIFEST).read_text()
    assert "scaling.npz" in manifest and "world_census.json" in manifest
    mtime = (d / pipeline.MANIFEST).stat().st_mtime_ns
    assert cli.main(["data", "census", "scaling", "--quick", "--out", str(d), "--quiet"]) == 0
    again = capsys.readouterr().out
    assert "wrote" not in again and again.count("up to date") == 2  # the timings are not measured again
    assert (d / pipeline.MANIFEST).stat().st_mtime_ns == mtime  # nothing changed: the manifest is not rewritten
    arrays, meta = pipeline.load_scaling(d)
    tables = pipeline.scaling_tables(arrays)
    assert set(tables) == {"median_us", "us_per_1000_states", "slopes", "memory_mb", "diagnostics"}
    assert meta["config"] == json.loads(json.dumps(asdict(pipeline.ScalingConfig.quick())))


def test_steps_are_listed_in_dependency_order():
    names = list(pipeline.STEPS)
    for step in pipeline.STEPS.values():
        assert all(names.index(n) < names.index(step.name) for n in step.needs)
