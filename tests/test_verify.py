"""The reproduction check (`make verify`): the comparison rule of every array, and the verdicts
of two trees, tested on small copies of the committed results."""

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from bbn.analysis import crossval
from bbn.report import compare, verify
from bbn.report.compare import EXACT, REPORTED, TOLERANT, compare_arrays, rule_for

REPO = Path(__file__).resolve().parents[1]
#: A few committed results: a paper experiment and its world, a sweep (with a wall time), a
#: summarised c-map result.
FILES = ("stationary.npz", "stationary.world.npz", "sweeps/bbn_C-x-gamma_stationary.npz", "c-map/C-5/single-change.npz")
TABLE = "claims.md"

needs_data = pytest.mark.skipif(
    not all((REPO / "data" / f).is_file() for f in FILES) or not (REPO / "paper" / TABLE).is_file(),
    reason="no committed data yet",
)


# --- the rule ----------------------------------------------------------------------------------------


@needs_data
def test_every_committed_array_has_a_stated_rule():
    unnamed = [
        f"{rel}:{name}"
        for rel, path in verify.data_files(REPO).items()
        for name in np.load(path).files
        if not rule_for(rel, name).explicit
    ]
    assert not unnamed, f"add a row to bbn.report.compare.RULES for {unnamed}"


@pytest.mark.parametrize(
    "rel, name, kind",
    [
        ("stationary.npz", "reward_ext", EXACT),
        ("kl-ucb/stationary.npz", "reward_ext", EXACT),
        ("stationary.npz", "agents", EXACT),
        ("stationary.npz", "eval_steps", EXACT),
        ("stationary.npz", "change_steps", EXACT),
        ("stationary.npz", "runs", EXACT),
        ("stationary.npz", "reward_int", TOLERANT),
        ("stationary.npz", "policy_value_error", TOLERANT),
        ("stationary.npz", "transition_error_l1", TOLERANT),
        ("stationary.world.npz", "P", TOLERANT),
        ("stationary.world.npz", "R", EXACT),
        ("crossval/re23/stationary.npz", "metric__cum_reward_final", EXACT),
        ("c-map/C-5/single-change.npz", "metric__recovery_time", EXACT),
        ("sensitivity/cr-sums/stationary.npz", "metric__l1_auc", TOLERANT),
        ("sweeps/bbn_C-x-gamma_stationary.npz", "cum_reward_final_mean", EXACT),
        ("sweeps/bbn_C-x-gamma_stationary.npz", "policy_value_error_final", TOLERANT),
        ("sweeps/bbn_C-x-gamma_stationary.npz", "cell_wall_time_s", REPORTED),
        ("sweeps/bbn_C-x-gamma_stationary.npz", "values_0", EXACT),
        ("scaling.npz", "times", REPORTED),
        ("scaling.npz", "fit_slope", REPORTED),
        ("scaling.npz", "n_states", EXACT),
    ],
)
def test_the_rule_of_each_kind_of_array(rel, name, kind):
    assert rule_for(rel, name).kind == kind


def test_an_array_no_rule_names_is_compared_exactly():
    rule = rule_for("new-study/x.npz", "something_new")
    assert rule.kind == EXACT and not rule.explicit


def test_exact_arrays_allow_no_difference_at_all():
    a = np.linspace(1, 2, 12).reshape(3, 4)
    b = a.copy()
    b[1, 2] *= 1 + 1e-15
    v = compare_arrays("reward_ext", a, b, rule_for("stationary.npz", "reward_ext"))
    assert v.status == "differs" and v.n_differ == 1 and v.first == (1, 2)
    assert "1 of 12 elements, first at [1, 2]" in v.text() and v.text().startswith("DIFFERS: reward_ext")


def test_tolerant_arrays_within_and_beyond_the_tolerance():
    rule = rule_for("stationary.npz", "policy_value_error")
    a = np.array([[0.0, 1.0, 20.0], [np.nan, np.inf, 3.0]])
    b = a.copy()
    b[0, 0] = 0.5 * compare.ATOL  # absolute floor near zero
    b[0, 2] *= 1 + 0.5 * compare.RTOL
    v = compare_arrays("policy_value_error", a, b, rule)
    assert v.status == "within tolerance" and v.n_differ == 2 and v.max_abs == pytest.approx(1e-8)
    assert v.text().startswith("within tolerance (max rel diff")
    b[1, 2] *= 1 + 10 * compare.RTOL
    v = compare_arrays("policy_value_error", a, b, rule)
    assert v.status == "differs" and v.n_differ == 1 and v.first == (1, 2) and "beyond rtol=1e-09" in v.detail
    b[1, 2] = 3.0
    b[1, 0] = 0.0  # NaN against a number
    assert compare_arrays("policy_value_error", a, b, rule).status == "differs"


def test_shapes_dtypes_strings_and_reported_arrays():
    exact = rule_for("stationary.npz", "agents")
    assert "shape (3,) against (4,)" in compare_arrays("runs", np.arange(3), np.arange(4), exact).detail
    v = compare_arrays("agents", np.array(["bbn", "beb"]), np.array(["bbn", "rmax"]), exact)
    assert v.status == "differs" and "'beb' against 'rmax'" in v.detail
    assert compare_arrays("agents", np.array(["bbn"]), np.array(["bbn"], dtype="<U14"), exact).status == "identical"
    timing = rule_for("sweeps/x.npz", "cell_wall_time_s")
    assert compare_arrays("cell_wall_time_s", np.ones(3), 2 * np.ones(3), timing).status == "not compared"


def test_hash_columns_are_masked_and_nothing_else():
    table = "| run | config hash | value |\n|---|---|---:|\n| 1 | c19a734bc6e38af8 | 0.5 |\n\ntext c19a734bc6e38af8\n"
    assert compare.mask_hashes(table) == table.replace("| c19a734bc6e38af8 |", "| <hash> |")
    other = table.replace("c19a734bc6e38af8 |", "0000000000000000 |")
    assert compare.compare_text("t.md", table, other).status == "identical"
    edited = table.replace("0.5", "0.6")
    v = compare.compare_text("t.md", table, edited)
    assert v.status == "differs" and "first at line 3" in v.detail and "0.6" in v.detail


def test_the_generated_tables_are_the_ones_marked_generated():
    marked = {p.name for p in (REPO / "paper").glob("*.md") if re.search("do not edit by hand", p.read_text(), re.I)}
    assert marked == set(verify.GENERATED_TABLES)


def test_a_table_lands_where_the_check_looks_for_it(tmp_path):
    path = crossval.write_markdown("# table\n", tmp_path)  # what notebook 09 does with OUT=tmp_path
    assert path == verify.table_path(tmp_path, "crossval.md")
    assert verify.table_path(REPO, "crossval.md") == REPO / "paper" / "crossval.md"


# --- two trees ------------------------------------------------------------------------------------------


def _tree(root: Path, layout: str) -> Path:
    """A copy of `FILES` and `TABLE`: in the repository's layout (paper/) or in OUT=DIR's (at the top)."""
    for rel in FILES:
        (root / "data" / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(REPO / "data" / rel, root / "data" / rel)
    table = root / "paper" / TABLE if layout == "repo" else root / TABLE
    table.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(REPO / "paper" / TABLE, table)
    return root


def _perturb(npz: Path, name: str, factor: float, index=None) -> tuple:
    with np.load(npz) as f:
        arrays = {k: f[k] for k in f.files}
    a = arrays[name]
    if index is None:
        index = tuple(int(i) for i in np.argwhere(np.abs(a) > 0.1)[0])  # an element that is not 0
    a[index] *= factor
    np.savez_compressed(npz, **arrays)
    return index


def _run(capsys, committed, scratch, *flags):
    rc = verify.main(["--compare", str(committed), str(scratch), *flags])
    return rc, capsys.readouterr().out


@pytest.fixture
def trees(tmp_path):
    return _tree(tmp_path / "committed", "repo"), _tree(tmp_path / "scratch", "out")


@needs_data
def test_an_identical_copy_agrees(trees, capsys):
    rc, out = _run(capsys, *trees)
    assert rc == 0
    lines = out.splitlines()
    assert [line.split(": ", 1)[0] for line in lines if not line.startswith(("#", "verify:"))] == [
        f"data/{f}" for f in sorted(FILES)
    ] + [f"paper/{TABLE}"]
    assert all(line.split(": ", 1)[1].startswith("identical") for line in lines[2:-1])
    assert "not compared, platform-dependent: cell_wall_time_s" in out
    assert re.match(r"verify: 5 identical, 0 within tolerance, 0 differ \(", lines[-1])


@needs_data
def test_a_perturbed_array_and_an_edited_table_line_differ(trees, capsys):
    committed, scratch = trees
    index = _perturb(scratch / "data" / "stationary.npz", "transition_error_l1", 1 + 1e-3)
    text = (scratch / TABLE).read_text().splitlines(keepends=True)
    row = next(i for i, line in enumerate(text) if line.startswith("| C1 |"))
    text[row] = text[row].replace("contradicted", "supported")
    (scratch / TABLE).write_text("".join(text))
    rc, out = _run(capsys, committed, scratch)
    assert rc == 1
    first = ", ".join(str(i) for i in index)
    assert f"data/stationary.npz: DIFFERS: transition_error_l1 (1 of 420,000 elements, first at [{first}]" in out
    assert f"paper/{TABLE}: DIFFERS: 1 line(s) differ, first at line {row + 1}:" in out
    assert out.splitlines()[-1].startswith("verify: 3 identical, 0 within tolerance, 2 differ")


@needs_data
def test_a_rounding_difference_of_a_tolerant_array_is_within_tolerance(trees, capsys):
    committed, scratch = trees
    _perturb(scratch / "data" / "stationary.npz", "policy_value_error", 1 + 1e-14)
    rc, out = _run(capsys, committed, scratch, "--arrays")
    assert rc == 0
    line = r"^data/stationary\.npz: within tolerance \(max rel diff [0-9.]+e-1[45] in policy_value_error"
    assert re.search(line, out, re.M)
    assert "    reward_ext: identical  [platform-independent: exact]" in out
    assert out.splitlines()[-1].startswith("verify: 4 identical, 1 within tolerance, 0 differ")


@needs_data
def test_the_same_rounding_of_an_exact_array_differs(trees, capsys):
    committed, scratch = trees
    _perturb(scratch / "data" / "sweeps" / "bbn_C-x-gamma_stationary.npz", "cum_reward_final", 1 + 1e-14)
    rc, out = _run(capsys, committed, scratch)
    assert rc == 1 and "bbn_C-x-gamma_stationary.npz: DIFFERS: cum_reward_final (1 of 700 elements" in out


@needs_data
def test_missing_and_extra_files(trees, capsys):
    committed, scratch = trees
    (scratch / "data" / "stationary.world.npz").rename(scratch / "data" / "other.world.npz")
    rc, out = _run(capsys, committed, scratch)
    assert rc == 1
    assert "data/stationary.world.npz: missing (committed, not regenerated)" in out
    assert "data/other.world.npz: extra (regenerated, not committed)" in out
    assert out.splitlines()[-1].startswith("verify: 4 identical, 0 within tolerance, 0 differ, 1 missing, 1 extra")
    (scratch / TABLE).unlink()
    assert f"paper/{TABLE}: missing" in _run(capsys, committed, scratch)[1]


def test_bad_folders_name_the_option(tmp_path, capsys):
    assert verify.main(["--compare", str(tmp_path / "nothing"), str(tmp_path)]) == 2
    assert "`--compare`" in capsys.readouterr().err
    (tmp_path / "a" / "data").mkdir(parents=True)
    (tmp_path / "b" / "data").mkdir(parents=True)
    assert verify.main(["--compare", str(tmp_path / "a"), str(tmp_path / "b")]) == 2  # nothing to compare
    with pytest.raises(SystemExit):
        verify.main([])


@needs_data
def test_the_committed_tree_agrees_with_itself(capsys):
    rc, out = _run(capsys, REPO, REPO)
    assert rc == 0 and " 0 differ" in out.splitlines()[-1]
    assert len(out.splitlines()) - 3 == len(verify.data_files(REPO)) + len(verify.GENERATED_TABLES)


@pytest.mark.skipif(shutil.which("make") is None, reason="no make")
def test_make_verify_regenerates_into_the_scratch_folder_only(tmp_path):
    def make(*args):
        return subprocess.run(["make", "--no-print-directory", *args], cwd=REPO, capture_output=True, text=True)

    scratch = tmp_path / "a scratch folder"  # paths with spaces are quoted
    plan = make("-n", "verify", f"VERIFY_OUT={scratch}")
    assert plan.returncode == 0, plan.stderr
    assert f'figures OUT="{scratch}"' in plan.stdout
    assert re.search(rf'-m bbn data +--out "{scratch}/data"', plan.stdout)  # the data, then the notebooks:
    assert re.search(rf'-m bbn.report.notebooks +--out "{scratch}" --jobs', plan.stdout)
    assert plan.stdout.rstrip().endswith(f'-m bbn.report.verify --compare . "{scratch}"')
    for out in ("", ".", str(REPO) + "/"):  # never the committed data/, figures/ and paper/
        refused = make("verify", f"VERIFY_OUT={out}")
        assert refused.returncode == 2 and "VERIFY_OUT must name a scratch folder" in refused.stderr
