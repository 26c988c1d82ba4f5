"""The reports' words: every term they use is defined in paper/glossary.md, and the generated reports
link it, say what "Holm p = 0.0006" is and why an agent can agree with a p below 0.05."""

import re

import pandas as pd

from bbn import io
from bbn.analysis import crossval
from bbn.analysis.verdicts import BASELINES, N_RESAMPLES, VERDICT_RULE
from bbn.report import markdown

GLOSSARY = (io.paths().paper / "glossary.md").read_text()
TERMS = [
    "MDE",
    "A12",
    "AUC",
    "Brown–Forsythe",
    "derange",
    "slot layout",
    "engine hash",
    "Holm",
    "CI",
    "L1",
    "UCB",
    "KL-UCB",
    "BBN",
    "BBN-ns",
    "ζ-R-Max",
    "ζ-EB",
    "R-Max",
    "BEB",
    "ε-greedy",
    "BCa",
    "SD, SE",
    "d/SD",
    "MDP",
    "Re23",
    "Lopes12",
    "local spread / local ratio",
    "between-agent gap",
    "equivalence margin",
    "config hash",
    "sidecar",
    "agent-step",
    "recovery time",
    "policy value error",
    "learning progress",
    "MOSS",
]


def _entries() -> dict[str, str]:
    return {m.group(1): m.group(2) for m in re.finditer(r"^\| \*\*(.+?)\*\*[^|]* \| (.+) \|$", GLOSSARY, flags=re.M)}


def test_every_term_has_an_entry():
    entries = _entries()
    missing = [t for t in TERMS if not any(t == k or k.startswith(t + " ") or t in k.split(", ") for k in entries)]
    assert not missing, missing
    assert all(len(text) > 20 for text in entries.values())


def test_d_names_the_raw_difference_only():
    entries = _entries()
    assert "mean(BBN) − mean(baseline)" in entries["d"] and "pooled standard deviation" in entries["d/SD"]
    assert "Cohen's d" not in VERDICT_RULE  # the standardised one is d/SD, not a second d
    assert "d/SD" in VERDICT_RULE


def test_the_rule_says_what_the_holm_floor_is():
    floor = len(BASELINES) * 2 / (N_RESAMPLES + 1)
    assert f"{floor:.4f}" == "0.0006" and f"Holm p = {floor:.4f} is the floor of this design" in VERDICT_RULE
    assert f"2 / ({N_RESAMPLES:,} + 1)" in VERDICT_RULE


def test_generated_reports_link_the_glossary():
    assert "[`glossary.md`](glossary.md)" in markdown._GLOSSARY
    text = markdown.claims_markdown({}, {}, [], ("pending (sweeps)", "none"))
    assert markdown._GLOSSARY in text and text.index(markdown._GLOSSARY) < text.index("## Verdict rule")


def test_crossval_report_explains_an_agreement_with_a_small_p():
    rows = []
    for variant in ("re23", "default"):
        for a in crossval.BASELINES:
            odd = variant == "re23" and a == "beb"
            rows.append(
                {
                    "variant": variant,
                    "agent": a,
                    "ours": 1477.0 if odd else 900.0,
                    "ours_se": 9.0,
                    "ours_n": 20,
                    "re23": 1450.0 if odd else 900.0,
                    "re23_se": 6.0,
                    "re23_n": 20,
                    "diff": 27.0 if odd else 0.0,
                    "ci_low": 8.0 if odd else -20.0,
                    "ci_high": 49.0 if odd else 20.0,
                    "diff_se": 2.6,
                    "perm_p": 0.0162 if odd else 0.9,
                    "margin": 120.5,
                    "verdict": "agrees",
                }
            )
    table = pd.DataFrame(rows).set_index(["variant", "agent"])
    text = crossval.verdict_markdown(table)
    assert "[`glossary.md`](glossary.md)" in text
    assert (
        "An agent can *agree* with a small permutation p and a CI that excludes 0 (BEB under `re23`: p = 0.016, "
        "CI [+8, +49]): agreement is tested against the equivalence margin (+-120.5), not against 0"
    ) in text
    table.loc[("re23", "beb"), "ci_low"] = -1.0
    assert "can *agree* with a small" not in crossval.verdict_markdown(table)
