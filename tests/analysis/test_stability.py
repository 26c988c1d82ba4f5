"""bbn.analysis.stability and stability_tables: k of N and seed-fragile on hand-made verdict tables; the
quick study: block 0 is the published runs bit for bit, the world study's worlds, the cached step."""

import json
import re

import numpy as np
import pandas as pd
import pytest
from scipy.stats import norm

from bbn import cli, io, pipeline
from bbn.analysis import claims as cl
from bbn.analysis import stability as sb
from bbn.analysis import stability_tables as st
from bbn.analysis import stats
from bbn.analysis.sensitivity import config_from_meta
from bbn.engine.config import EXPERIMENTS
from bbn.engine.experiments import compute, data_paths, load
from bbn.engine.runner import worlds_for_runs
from bbn.report import markdown
from bbn.world.gridworld import GridConfig
from bbn.world.mdp import load_world

S, N, C, I = "supported", "not supported", "contradicted", "inconclusive"  # noqa: E741 (the verdict codes)


# --- k of N on hand-made tables -------------------------------------------------------------------
def test_distribution_counts_most_frequent_first():
    assert st.distribution([S] * 6 + [I] * 3 + [N]) == "S 6, I 3, N 1"
    assert st.distribution([I, C, C, I]) == "C 2, I 2"  # a tie: in the order S, N, C, I
    assert st.distribution([N]) == "N 1"
    with pytest.raises(ValueError, match="`verdicts`"):
        st.distribution(["maybe"])


def test_fragile_rule_is_fewer_than_8_of_10():
    assert [st.is_fragile(k, 10) for k in range(11)] == [True] * 8 + [False] * 3
    assert st.is_fragile(2, 3) and not st.is_fragile(3, 3)  # 2 < 0.8 x 3
    assert not st.is_fragile(1, 1)
    for k, n in ((11, 10), (-1, 10), (0, 0)):
        with pytest.raises(ValueError, match="`k`"):
            st.is_fragile(k, n)


def _units(rows):
    """(index, claim, role, part, verdict) rows as a units table."""
    return pd.DataFrame(rows, columns=["index", *st.KEY, "verdict"])


def test_agreement_counts_k_of_n_per_verdict():
    seeds = [S, S, S, I, S, N, S, I, S, S]  # 7 of 10 give S: fragile
    rows = [(i, "C2", "primary", "claim", v) for i, v in enumerate(seeds)]
    rows += [(i, "C2", "primary", "l1_final vs zeta-eb", S if i < 8 else I) for i in range(10)]  # 8 of 10
    rows += [(i, "C7", "primary", "claim", N) for i in range(10)]
    published = pd.DataFrame(
        [("C2", "primary", "claim", S), ("C2", "primary", "l1_final vs zeta-eb", S), ("C7", "primary", "claim", C)],
        columns=[*st.KEY, "verdict"],
    )
    a = st.agreement(_units(rows), published)
    assert list(a["k"]) == [7, 8, 0] and list(a["n"]) == [10, 10, 10]
    assert list(a["distribution"]) == ["S 7, I 2, N 1", "S 8, I 2", "N 10"]
    assert list(a["fragile"]) == [True, False, True]
    assert list(a["published"]) == [S, S, C]
    with pytest.raises(ValueError, match="never decide"):
        st.agreement(_units(rows[:10]), published)


def _long(study, index, c1_parts, c2_parts, roles=("primary", "secondary (metric l1_auc)")):
    """A hand-made table of decided parts: C1 with two parts, C2 with one, in each of `roles`."""
    rows = []
    for role in roles:
        for claim, parts in (("C1", c1_parts), ("C2", c2_parts)):
            verdict = cl.combine_verdicts(parts)
            for b, v in zip(("zeta-rmax", "zeta-eb"), parts):
                rows.append(
                    {
                        "column": "default",
                        "study": study,
                        "index": index,
                        "claim": claim,
                        "role": role,
                        "variant": "bbn",
                        "metric": "l1_final",
                        "baseline": b,
                        "verdict": v,
                        "claim_verdict": verdict,
                        "diff": 0.0,
                        "se": 0.0,
                        "ci_low": 0.0,
                        "ci_high": 0.0,
                        "p_holm": 1.0,
                        "margin": 0.0,
                    }
                )
    return pd.DataFrame(rows)


def test_stability_tables_from_hand_made_verdicts():
    frames = [_long("seeds", b, [S, S] if b < 7 else [S, I], [N]) for b in range(10)]
    frames += [_long("worlds", w, [C, S] if w < 14 else [S, S], [I]) for w in range(11, 21)]
    frames.append(_long("pooled", 0, [S, S], [N], roles=("primary",)))
    stab = st.Stability(pd.concat(frames, ignore_index=True), sb.StabilityConfig())
    units = st.verdict_units(frames[0])
    assert list(units["part"][:3]) == [st.CLAIM_PART, "l1_final vs zeta-rmax", "l1_final vs zeta-eb"]
    assert list(stab.published()["verdict"][:3]) == [S, S, S]  # block 0
    seeds = stab.agreement("seeds").set_index(list(st.KEY))
    assert seeds.loc[("C1", "primary", st.CLAIM_PART), ["k", "distribution", "fragile"]].tolist() == [
        7,
        "S 7, I 3",
        True,
    ]
    assert seeds.loc[("C1", "primary", "l1_final vs zeta-eb"), "fragile"]
    assert not seeds.loc[("C1", "primary", "l1_final vs zeta-rmax"), "fragile"]
    assert seeds.loc[("C2", "primary", st.CLAIM_PART), "pooled"] == N
    assert seeds.loc[("C2", "secondary (metric l1_auc)", st.CLAIM_PART), "pooled"] == ""  # pooled: primary only
    worlds = stab.agreement("worlds").set_index(list(st.KEY))
    assert "fragile" not in worlds.columns  # seed-fragile belongs to the seed study
    assert worlds.loc[("C1", "primary", st.CLAIM_PART), ["k", "distribution"]].tolist() == [7, "S 7, C 3"]
    assert worlds.loc[("C2", "primary", st.CLAIM_PART), ["published", "k"]].tolist() == [N, 0]
    prim = stab.primary()
    assert list(prim.index) == ["C1", "C2"] and prim.loc["C1", "seeds_k"] == 7 and prim.loc["C2", "worlds"] == "I 10"
    assert stab.fragile_claims() == ("C1",)


def test_the_mde_of_the_pooled_runs_is_defined():
    # SciPy's noncentral t cdf is NaN deep in its left tail at 200 vs 200 runs: the pooled check needs it
    mde = stats.min_detectable_effect(200, 200)
    assert abs(mde - (norm.ppf(0.975) + norm.ppf(0.8)) * np.sqrt(2 / 200)) < 0.005  # the normal approximation
    assert stats.min_detectable_effect(20, 20) == pytest.approx(0.9091, abs=1e-4)


def test_config_is_validated():
    for field in ("n_seeds", "n_worlds", "first_world_seed", "n_resamples"):
        with pytest.raises(ValueError, match=f"`{field}`"):
            sb.StabilityConfig(**{field: 0})
    assert sb.StabilityConfig().world_seeds() == tuple(range(1, 11))


# --- the quick study ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    d = tmp_path_factory.mktemp("stability") / "data"
    assert cli.main(["data", "experiments", "stability", "--quick", "--out", str(d), "--quiet"]) == 0
    return d


def test_block_0_is_the_published_runs_bit_for_bit(quick):
    cfg = sb.StabilityConfig.quick()
    for name in EXPERIMENTS:
        primary, meta = load(name, quick)
        base = config_from_meta(meta)
        study = sb.seeds_config(base, cfg)
        assert study.n_runs == cfg.n_seeds * base.n_runs and study.seed == base.seed
        assert study.agents == sb.study_agents(name) and ("bbn-ns" in study.agents) == (name != "stationary")
        res, _ = compute(study, progress=False)
        R, agents = base.n_runs, [str(a) for a in primary["agents"]]
        for k, agent in enumerate(study.agents):
            j = agents.index(agent)
            assert np.array_equal(res.reward_ext[k, :R], primary["reward_ext"][j]), (name, agent)
            assert np.array_equal(res.transition_error_l1[k, :R], primary["transition_error_l1"][j]), (name, agent)
        stored, _ = load(name, sb.study_dir(quick, "seeds"))  # and the stored per-run metrics, block 0
        s0 = cl.summarise(primary)
        for k, agent in enumerate(stored["agents"]):
            for key in (key for key in s0 if key.startswith(cl.SUMMARY_PREFIX)):
                assert np.array_equal(stored[key][k, :R], s0[key][agents.index(str(agent))])
                assert not np.array_equal(stored[key][k, R : 2 * R], s0[key][agents.index(str(agent))])


def test_worlds_are_those_of_the_root_seeds(quick):
    cfg = sb.StabilityConfig.quick()
    _, meta = load("periodic-change", sb.study_dir(quick, "worlds"))
    study = config_from_meta(meta)
    assert study.seed == cfg.world_runs_seed and len(study.world_files) == cfg.n_worlds
    for s, f in zip(cfg.world_seeds(), study.world_files):
        (mdp,), _ = worlds_for_runs([0], s, world=None, world_per_run=False, grid=GridConfig())
        assert np.array_equal(load_world(f).P, mdp.P)  # the world of `run --seed s`
    (paper,), _ = worlds_for_runs([0], 0, world=None, world_per_run=False, grid=GridConfig())
    assert not any(np.array_equal(load_world(f).P, paper.P) for f in study.world_files)


def test_verdicts_are_stored_and_published_verdicts_are_the_claims(quick, tmp_path):
    cfg = sb.StabilityConfig.quick()
    stab = st.load_stability(quick)
    long = stab.long
    assert sorted(set(long["study"])) == ["pooled", "seeds", "worlds"]
    assert sorted(set(long.loc[long["study"] == "seeds", "index"])) == list(range(cfg.n_seeds))
    assert sorted(set(long.loc[long["study"] == "worlds", "index"])) == list(cfg.world_seeds())
    pooled_roles = set(long.loc[long["study"] == "pooled", "role"])
    assert "primary" in pooled_roles and not any(r.startswith("secondary (metric") for r in pooled_roles)
    assert set(long["column"]) == {c.label for c in sb.COLUMNS}
    assert set(long.loc[long["study"] == "worlds", "column"]) == {"default"}  # the other worlds decide the default
    data, metas = cl.load_data(quick)
    results = cl.decide_claims(data, n_resamples=cfg.n_resamples)
    pub = stab.agreement("seeds")
    pub = pub[pub["part"] == st.CLAIM_PART]
    assert list(pub["published"]) == [r.verdict for r in results] and list(pub["claim"]) == [
        r.claim.id for r in results
    ]
    assert (pub["k"] >= 1).all() and (pub["n"] == cfg.n_seeds).all()
    # paper/claims.md: a column and a section with the same counts; none without stability data
    text = markdown.write_claims_markdown(quick, tmp_path / "claims.md", n_resamples=cfg.n_resamples)
    assert f"seed blocks giving it (of {cfg.n_seeds})" in text and "## How stable the verdicts are" in text
    assert "**seed-fragile**" in text and "### Other worlds" in text
    plain = markdown.claims_markdown(data, metas, results, cl.decide_robustness(quick))
    assert "seed blocks giving it" not in plain and "How stable" not in plain
    bad = st.Stability(
        long.assign(claim_verdict=np.where(long["claim"] == "C1", "contradicted", long["claim_verdict"])), stab.config
    )
    if results[0].verdict != "contradicted":
        with pytest.raises(ValueError, match="same resamples"):
            markdown.claims_markdown(data, metas, results, cl.decide_robustness(quick), stability=bad)


def test_the_figure_has_both_panels(quick):
    from bbn.report.stability_figures import stability_figure

    fig = stability_figure(st.load_stability(quick))
    assert len(fig.axes) == 2
    assert "Seeds of the runs" in fig.axes[0].get_title() and "Other worlds" in fig.axes[1].get_title()


def test_step_is_cached_verified_and_checks_block_0(quick, capsys):
    args = ["data", "stability", "--quick", "--out", str(quick), "--quiet"]
    npz, side = sb.verdict_paths(quick)
    before = npz.stat().st_mtime_ns
    pipeline.require("stability", quick, quick=True)
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    n_parts = int(re.search(r"(\d+) parts \(0 computed now\)", out).group(1))
    assert n_parts > 7 and npz.stat().st_mtime_ns == before
    # a damaged verdict file: the step says so and decides again; then it is up to date
    npz.write_bytes(npz.read_bytes()[:100])
    with pytest.raises(ValueError, match="python -m bbn data stability"):
        st.load_stability(quick)
    assert cli.main(args) == 0
    captured = capsys.readouterr()
    assert f"{n_parts} parts (1 computed now)" in captured.out and "verdicts.npz" in captured.err
    assert st.load_stability(quick) is not None
    # verdicts decided from other primary data are refused by the report
    meta = json.loads(side.read_text())
    saved = side.read_text()
    meta["inputs"]["primary/stationary"] = "0" * 64
    side.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="other primary data"):
        st.load_stability(quick)
    side.write_text(saved)
    # a seed study whose block 0 is not the published runs (an intact, consistent file) is refused
    seeds_npz, seeds_side = data_paths("stationary", sb.study_dir(quick, "seeds"))
    arrays, smeta = io.read_result(seeds_npz, seeds_side)
    original = {k: v.copy() for k, v in arrays.items()}
    arrays["metric__l1_final"][0, 0] += 1.0
    io.write_result(seeds_npz, seeds_side, arrays, {k: v for k, v in smeta.items() if k != io.ARRAYS_HASH_KEY})
    with pytest.raises(ValueError, match="block 0 of the stability study of stationary"):
        sb.decide_stability(quick, sb.StabilityConfig.quick())
    io.write_result(seeds_npz, seeds_side, original, {k: v for k, v in smeta.items() if k != io.ARRAYS_HASH_KEY})
    assert sb.is_current(quick, sb.StabilityConfig.quick())


def test_without_data(tmp_path):
    assert st.load_stability(tmp_path) is None and st.seed_fragile_claims(tmp_path) is None
    with pytest.raises(ValueError, match=r"python -m bbn data stability --quick"):
        pipeline.require("stability", tmp_path, quick=True)
