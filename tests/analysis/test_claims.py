"""bbn.analysis.claims: the verdict rule on hand-made fixtures, the metrics, and paper/claims.md vs data/."""

import json

import numpy as np
import pytest

from bbn import io
from bbn.analysis import claims as cl
from bbn.analysis import verdicts
from bbn.analysis.metrics import change_windows
from bbn.engine.config import EXPERIMENTS
from bbn.report import markdown

AGENTS = ("bbn", "bbn-ns", "zeta-rmax", "zeta-eb", "epsilon-greedy")
FAST = 999  # resamples in these tests (the permutation p is still far below 0.05 for separated samples)


def fake_arrays(final_l1=None, reward=None, n_steps=5, change_steps=()):
    """Arrays of a fake experiment: per-agent final L1 values (runs,) held constant over the steps,
    and/or per-agent rewards (runs, steps); agents missing from a dict get zeros."""
    n_runs = len(next(iter((final_l1 or reward).values())))
    if reward is not None:
        n_steps = next(iter(reward.values())).shape[1]
    l1 = np.zeros((len(AGENTS), n_runs, n_steps))
    rew = np.zeros((len(AGENTS), n_runs, n_steps))
    for k, a in enumerate(AGENTS):
        if final_l1 and a in final_l1:
            l1[k] = np.asarray(final_l1[a], dtype=float)[:, None]
        if reward and a in reward:
            rew[k] = reward[a]
    return {
        "agents": np.array(AGENTS),
        "reward_ext": rew,
        "reward_int": np.zeros_like(rew),
        "transition_error_l1": l1,
        "change_steps": np.array(change_steps, dtype=int),
    }


def decide(claim_id, arrays, setting="stationary", constants=None):
    spec = next(c for c in cl.CLAIMS if c.id == claim_id)
    res = cl.decide_claims({setting: arrays}, claims=[spec], n_resamples=FAST, constants=constants)
    return next(r for r in res if r.role == "primary")


NOISE = np.linspace(-1.0, 1.0, 12)  # deterministic "noise", mean 0, SD ~0.63


# --- the verdict rule on single parts -------------------------------------------------------------
@pytest.mark.parametrize(
    "relation, hib, diff, lo, hi, p, margin, expected",
    [
        ("better", True, 5.0, 2.0, 8.0, 0.001, 3.0, "supported"),
        ("better", True, -5.0, -8.0, -2.0, 0.001, 3.0, "contradicted"),
        ("better", True, 0.5, -1.0, 2.0, 0.30, 3.0, "not supported"),  # CI upper bound 2 < margin 3
        ("better", True, 0.5, -1.0, 4.0, 0.30, 3.0, "inconclusive"),  # CI reaches the margin
        ("better", False, -5.0, -8.0, -2.0, 0.001, 3.0, "supported"),  # lower is better
        ("worse", True, -5.0, -8.0, -2.0, 0.001, 3.0, "supported"),
        ("worse", False, -5.0, -8.0, -2.0, 0.001, 3.0, "contradicted"),
        ("worse", True, 0.0, -2.0, 2.0, 0.9, 3.0, "not supported"),  # lower bound -2 > -margin
        ("better", True, 5.0, 2.0, 8.0, 0.06, 3.0, "inconclusive"),  # Holm p decides, not the CI
        ("better", True, 0.0, np.nan, np.nan, np.nan, 0.0, "inconclusive"),  # undefined test
        ("not worse", True, -1.0, -2.0, 0.5, 0.4, 3.0, "supported"),  # any shortfall < margin
        ("not worse", True, -1.0, -4.0, 0.5, 0.4, 3.0, "inconclusive"),
        ("not worse", True, -5.0, -8.0, -2.0, 0.001, 3.0, "contradicted"),
        ("not worse", True, 5.0, 2.0, 8.0, 0.001, 3.0, "supported"),
        ("not worse", False, 1.0, -0.5, 4.0, 0.4, 3.0, "inconclusive"),  # error may be 4 higher
    ],
)
def test_part_verdict(relation, hib, diff, lo, hi, p, margin, expected):
    got = cl.part_verdict(relation, higher_is_better=hib, diff=diff, ci_low=lo, ci_high=hi, p=p, margin=margin)
    assert got == expected


def test_part_verdict_rejects_bad_input():
    with pytest.raises(ValueError, match="relation"):
        cl.part_verdict("faster", higher_is_better=True, diff=0, ci_low=0, ci_high=0, p=1, margin=1)
    with pytest.raises(ValueError, match="margin"):
        cl.part_verdict("better", higher_is_better=True, diff=0, ci_low=0, ci_high=0, p=1, margin=-1)


@pytest.mark.parametrize(
    "parts, expected",
    [
        (["supported", "supported", "supported"], "supported"),
        (["supported", "contradicted", "not supported"], "contradicted"),
        (["supported", "not supported", "inconclusive"], "not supported"),
        (["supported", "inconclusive"], "inconclusive"),
        (["inconclusive"], "inconclusive"),
    ],
)
def test_combine_verdicts(parts, expected):
    assert cl.combine_verdicts(parts) == expected


def test_combine_verdicts_rejects_unknown():
    with pytest.raises(ValueError, match="verdicts"):
        cl.combine_verdicts(["maybe"])
    with pytest.raises(ValueError, match="empty"):
        cl.combine_verdicts([])


# --- whole claims on hand-made experiments --------------------------------------------------------
def test_clearly_supported_claim():
    # C2: BBN's final L1 error far below every baseline's
    arrays = fake_arrays(
        {
            "bbn": 0.10 + 0.01 * NOISE,
            "zeta-rmax": 0.30 + 0.01 * NOISE,
            "zeta-eb": 0.25 + 0.01 * NOISE,
            "epsilon-greedy": 0.40 + 0.01 * NOISE,
        }
    )
    r = decide("C2", arrays)
    assert r.verdict == "supported"
    assert all(p.row["p"] < 0.05 and p.row["diff"] < 0 for p in r.parts)


def test_clearly_contradicted_claim():
    arrays = fake_arrays(
        {
            "bbn": 0.50 + 0.01 * NOISE,
            "zeta-rmax": 0.30 + 0.01 * NOISE,
            "zeta-eb": 0.25 + 0.01 * NOISE,
            "epsilon-greedy": 0.40 + 0.01 * NOISE,
        }
    )
    assert decide("C2", arrays).verdict == "contradicted"


def test_inconclusive_claim():
    # twelve runs, BBN lower by 0.6 SD: not significant, yet the CI reaches effects beyond the MDE
    arrays = fake_arrays(
        {
            "bbn": 0.296 + 0.01 * NOISE,
            "zeta-rmax": 0.30 + 0.01 * NOISE,
            "zeta-eb": 0.30 + 0.01 * NOISE,
            "epsilon-greedy": 0.30 + 0.01 * NOISE,
        }
    )
    r = decide("C2", arrays)
    assert r.verdict == "inconclusive"
    for p in r.parts:
        assert p.verdict == "inconclusive" and p.row["p"] >= 0.05 and p.row["ci_low"] < -p.row["mde"]


def test_not_supported_claim():
    # twenty runs; BBN as good as zeta-R-Max and zeta-EB, whose spread to epsilon-greedy (0.3) sets the
    # margin (0.03): the CI excludes effects as large as the margin, however few the runs
    x = 0.30 + 0.01 * np.linspace(-1, 1, 20)
    arrays = fake_arrays({"bbn": x, "zeta-rmax": x, "zeta-eb": x, "epsilon-greedy": x + 0.3})
    r = decide("C2", arrays)
    assert r.verdict == "not supported"
    assert [p.verdict for p in r.parts] == ["not supported", "not supported", "supported"]
    for p in r.parts[:2]:
        assert abs(p.row["diff"]) < 1e-12 and p.row["margin"] == pytest.approx(0.03)
        assert -p.row["margin"] < p.row["ci_low"] and p.row["ci_high"] < p.row["mde"]  # the MDE would not say it


def test_margins_are_fixed_by_the_published_runs():
    # the same comparison decided with the margins of other (published) runs: a larger margin says
    # "not supported" where the data's own margin (0: identical baselines) cannot
    x = 0.30 + 0.01 * np.linspace(-1, 1, 20)
    same = fake_arrays({a: x for a in ("bbn", "zeta-rmax", "zeta-eb", "epsilon-greedy")})
    spec = next(c for c in cl.CLAIMS if c.id == "C2")
    own = cl.decide_claims({"stationary": same}, claims=[spec], n_resamples=FAST)[0]
    assert own.verdict == "inconclusive" and all(p.row["margin"] == 0 for p in own.parts)
    wide = cl.rule_constants(
        {"stationary": fake_arrays({"bbn": x, "zeta-rmax": x, "zeta-eb": x, "epsilon-greedy": x + 0.3})}
    )
    fixed = cl.decide_claims({"stationary": same}, claims=[spec], n_resamples=FAST, constants=wide)[0]
    assert fixed.verdict == "not supported"
    mde = cl.decide_claims({"stationary": same}, claims=[spec], n_resamples=FAST, rule="mde-margin")[0]
    assert mde.verdict == "not supported" and all(p.row["margin"] == p.row["mde"] for p in mde.parts)


def test_compound_claim_only_zeta_rmax_better():
    # C1: BBN below zeta-R-Max, equal to zeta-EB (not worse within the margin), above epsilon-greedy
    base = 10.0 + NOISE[:, None] * np.ones((1, 4))
    reward = {"bbn": base, "zeta-rmax": base + 5, "zeta-eb": base.copy(), "epsilon-greedy": base - 5}
    published = cl.rule_constants({"stationary": fake_arrays(reward=reward)})
    r = decide("C1", fake_arrays(reward=reward))
    assert [p.verdict for p in r.parts] == ["supported", "supported", "supported"]
    assert r.verdict == "supported"
    reward["epsilon-greedy"] = base + 5  # now a second baseline beats BBN: "only" fails
    r = decide("C1", fake_arrays(reward=reward), constants=published)
    assert [p.verdict for p in r.parts] == ["supported", "supported", "contradicted"]
    assert r.verdict == "contradicted"


def test_variance_claim_uses_brown_forsythe():
    rng = np.random.default_rng(3)
    n, T = 20, 3
    steps = np.arange(200, 1000, 200)
    reward = {a: np.full((n, T), 1.0) + rng.normal(0, 5.0, (n, 1)) for a in AGENTS}
    reward["bbn"] = np.full((n, T), 1.0) + rng.normal(0, 0.1, (n, 1))
    l1 = {a: 0.3 + rng.normal(0, 0.05, n) for a in AGENTS}
    l1["bbn"] = 0.3 + rng.normal(0, 0.001, n)
    arrays = fake_arrays(final_l1=l1, reward=reward, change_steps=steps[steps < T])
    r = decide("C7", arrays, setting="periodic-change")
    assert r.verdict == "supported"
    for p in r.parts:
        assert p.row["p"] == p.row["bf_p_holm"] < 0.05 and p.row["sd_a"] < p.row["sd_b"]


def test_rows_and_roles():
    arrays = fake_arrays({a: 0.3 + 0.01 * NOISE for a in AGENTS})
    res = cl.decide_claims({"stationary": arrays}, claims=[cl.CLAIMS[1]], n_resamples=FAST)
    assert [r.role for r in res] == ["primary", "secondary (metric l1_auc)"]
    c3 = next(c for c in cl.CLAIMS if c.id == "C3")
    reward = {a: np.ones((12, 1000)) * (k + 1) + NOISE[:, None] for k, a in enumerate(AGENTS)}
    res = cl.decide_claims(
        {"single-change": fake_arrays(reward=reward, change_steps=[900])},
        claims=[c3],
        secondary_metrics=False,
        n_resamples=FAST,
    )
    assert [(r.variant, r.role) for r in res] == [("bbn", "primary"), ("bbn-ns", "secondary (variant bbn-ns)")]


def test_family_rows_do_not_depend_on_other_rows():
    arrays = fake_arrays({a: 0.3 + 0.01 * np.roll(NOISE, k) for k, a in enumerate(AGENTS)})
    a = cl.decide_claims({"stationary": arrays}, claims=[cl.CLAIMS[1]], n_resamples=FAST)
    b = cl.decide_claims({"stationary": arrays}, claims=[cl.CLAIMS[0], cl.CLAIMS[1]], n_resamples=FAST)
    rows_a = [p.row for p in a[0].parts]
    rows_b = [p.row for r in b if r.claim.id == "C2" and r.role == "primary" for p in r.parts]
    assert rows_a == rows_b


# --- metrics ----------------------------------------------------------------------------------
def test_metrics_by_hand():
    reward = np.zeros((1, 1, 1200))
    reward[0, 0, 899] = 1.0  # before the change
    reward[0, 0, 900:903] = 2.0  # in the window
    reward[0, 0, 1199] = 5.0  # in the window: [900, 1200)
    l1 = np.full((1, 1, 1200), 0.2)
    l1[0, 0, 900:950] = 0.5  # error jumps at the change and is back from step 950 on
    arrays = {
        "agents": np.array(["bbn"]),
        "reward_ext": reward,
        "transition_error_l1": l1,
        "change_steps": np.array([900]),
    }
    v = lambda m: cl.metric_values(arrays, m)["bbn"][0]  # noqa: E731
    assert v("cum_reward_1000") == 7.0
    assert v("cum_reward_final") == 12.0
    assert v("reward_after_change") == 11.0
    assert v("recovery_time") == 50.0
    assert v("l1_final") == pytest.approx(0.2)
    assert v("l1_excess_after_change") == pytest.approx(0.3 * 50 / 300)
    assert v("cum_reward_auc") == pytest.approx(np.cumsum(reward[0, 0]).mean())


def test_periodic_windows_and_spread():
    assert change_windows([200, 400, 600], 700) == [(200, 400), (400, 600), (600, 700)]
    assert change_windows([900], 1000) == [(900, 1000)]
    reward = np.zeros((1, 3, 700))
    reward[0, :, 200] = [1.0, 2.0, 6.0]  # first window only
    reward[0, :, 650] = 3.0  # last window
    arrays = {
        "agents": np.array(["bbn"]),
        "reward_ext": reward,
        "transition_error_l1": np.ones_like(reward),
        "change_steps": np.array([200, 400, 600]),
    }
    np.testing.assert_allclose(cl.metric_values(arrays, "reward_after_change")["bbn"], [4 / 3, 5 / 3, 3.0])
    np.testing.assert_allclose(cl.metric_values(arrays, "spread_cum_reward_final")["bbn"], [1.0, 0.0, 4.0])
    with pytest.raises(ValueError, match="metric"):
        cl.metric_values(arrays, "reward_per_joule")


def test_metric_needing_a_change_refuses_stationary():
    arrays = fake_arrays({a: 0.3 + 0.01 * NOISE for a in AGENTS})
    with pytest.raises(ValueError, match="change"):
        cl.metric_values(arrays, "reward_after_change")
    assert "recovery_time" not in set(cl.per_run_metrics(arrays)["metric"])


def test_robustness_pending_and_hook(tmp_path):
    assert cl.decide_robustness(tmp_path)[0] == cl.PENDING
    # an incomplete set of sweeps (one small sweep of one agent in one setting) is still pending
    from bbn.analysis.sweep_grid import Sweep
    from bbn.analysis.sweeps import run_sweeps

    run_sweeps([Sweep("stationary", "bbn", (("C", (1.0, 5.0)),), n_runs=2, n_steps=60)], tmp_path, progress=False)
    verdict, why = cl.decide_robustness(tmp_path)
    assert verdict == cl.PENDING and "incomplete" in why


# --- the markdown ---------------------------------------------------------------------------------
def _fake_dataset():
    rng = np.random.default_rng(0)
    n, T = 6, 1000

    def exp(changes):
        reward = {a: rng.normal(0, 1, (n, T)) for a in AGENTS}
        arrays = fake_arrays(reward=reward, change_steps=changes)
        arrays["transition_error_l1"] = np.abs(rng.normal(0.3, 0.05, arrays["reward_ext"].shape))
        return arrays

    data = {"stationary": exp([]), "single-change": exp([900]), "periodic-change": exp([200, 400, 600, 800])}
    metas = {
        k: {"config": {"seed": 0}, "world": "fake", "config_hash": "0" * 16, "source_hash": "f" * 64} for k in data
    }
    return data, metas


def test_markdown_is_deterministic_and_states_the_rule_first(tmp_path):
    data, metas = _fake_dataset()
    texts = []
    for _ in range(2):
        res = cl.decide_claims(data, n_resamples=99)
        texts.append(markdown.claims_markdown(data, metas, res, cl.decide_robustness(tmp_path)))
    assert texts[0] == texts[1]
    t = texts[0]
    assert t.index("## Verdict rule") < t.index("## Verdicts") < t.index("## Every part")
    for c in [*cl.CLAIMS, verdicts.ROBUSTNESS_CLAIM]:
        assert f"| {c.id} |" in t
    assert "pending (sweeps)" in t and str(tmp_path) not in t


def test_committed_claims_match_committed_data(tmp_path):
    missing = [e for e in EXPERIMENTS if not (io.paths().data / f"{e}.npz").is_file()]
    if missing:
        pytest.skip(f"data/ has no experiment file for {', '.join(missing)} yet (run the notebooks or `make data`)")
    committed = io.paths().root / "paper" / "claims.md"
    assert committed.is_file(), "paper/claims.md is missing: execute notebooks/04_statistics.ipynb"
    for e in EXPERIMENTS:  # the sidecar exists and names its config: the markdown quotes it
        assert json.loads((io.paths().data / f"{e}.json").read_text())["config_hash"]
    text = markdown.write_claims_markdown(io.paths().data, tmp_path / "claims.md")
    assert (tmp_path / "claims.md").read_text() == text
    assert text == committed.read_text(), (
        "paper/claims.md does not match data/: re-execute notebooks/04_statistics.ipynb"
    )
