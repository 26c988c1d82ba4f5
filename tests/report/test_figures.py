"""The analysis figures say what they show: one stated sign convention in the forest plot (with C8),
zoomed final values for the L1 panels, keyed verdict grids with readable text, titled cross-validation."""

import colorsys

import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import to_rgb, to_rgba

from bbn import io
from bbn.analysis import claims as cl
from bbn.engine.config import EXPERIMENTS
from bbn.report import figures, plots


def _hue(colour: str) -> float:
    return 360.0 * colorsys.rgb_to_hsv(*to_rgb(colour))[0]


def test_zeta_agents_have_far_apart_hues():
    gap = abs(_hue(plots.agent_style("zeta-rmax").color) - _hue(plots.agent_style("zeta-eb").color))
    assert min(gap, 360.0 - gap) > 60.0  # not two blues


@pytest.mark.parametrize("variant, original", [("bbn-klucb", "bbn"), ("bbn-ns-klucb", "bbn-ns")])
def test_klucb_variants_differ_from_their_originals_in_every_cue(variant, original):
    a, b = plots.agent_style(variant), plots.agent_style(original)
    assert a.color != b.color and a.marker != b.marker and str(a.linestyle) != str(b.linestyle)


def test_l1_panels_carry_the_final_values_with_their_cis():
    rng = np.random.default_rng(1)
    err = 0.2 + 0.01 * rng.random((2, 5, 30)) + np.array([0.0, 0.015])[:, None, None]
    arrays = {
        "agents": np.array(["bbn", "zeta-eb"]),
        "reward_ext": np.zeros((2, 5, 30)),
        "transition_error_l1": err,
        "change_steps": np.array([], int),
    }
    with plots.style():
        fig = plots.Figure()
        ax = fig.add_subplot()
        plots.transition_error_panel(ax, arrays, ["bbn", "zeta-eb"])
    (inset,) = ax.child_axes
    assert [t.get_text() for t in inset.get_yticklabels()] == ["BBN", "ζ-EB"]
    assert "mean ± 95% CI" in inset.get_title(loc="right")
    points = [line.get_xdata()[0] for line in inset.lines if line.get_marker() in ("o", "^")]
    assert np.allclose(points, err[:, :, -1].mean(axis=1))
    lo, hi = inset.get_xlim()
    assert hi - lo < 0.1  # zoomed: the 0.015 gap is a visible share of the axis
    ax2 = plots.Figure().add_subplot()
    plots.transition_error_panel(ax2, arrays, ["bbn"], final_inset=False)
    assert not ax2.child_axes


@pytest.fixture(scope="module")
def primary():
    data, _ = cl.load_data(io.paths().data)
    return cl.decide_claims(data, secondary_metrics=False, n_resamples=99)


def _c8():
    rows = [
        {"yardstick": y, "metric": m, "setting": e, "local_ratio": r, "part_verdict": v, "verdict": v}
        for y, r, v in (("default", 1.2, "contradicted"), ("c8-with-epsilon-greedy", 0.6, "supported"))
        for m in ("cum_reward_final", "l1_final")
        for e in EXPERIMENTS
    ]
    return pd.DataFrame(rows)


def test_forest_states_one_sign_convention_keys_its_marks_and_shows_c8(primary):
    fig = figures.forest_figure(primary, c8=_c8())
    ax, c8_ax = fig.axes
    label = ax.get_xlabel()
    assert "d / pooled SD" in label and "right = BBN better" in label and "× −1" in label
    assert "mean(BBN) − mean(baseline)" in label
    texts = " ".join(t.get_text() for t in ax.texts)
    for mark, words in figures.FOREST_MARKS.values():
        assert f"{mark}   {words}" in texts
    assert ">=" not in texts
    assert len(c8_ax.get_yticklabels()) == 12 and "local ratio" in c8_ax.get_xlabel()
    assert "C8" in ax.get_title() and "default: contradicted" in c8_ax.get_xlabel()
    # the parts on the right of 0 are the ones where BBN is better, whatever the metric's direction
    items = [pr for r in primary if r.role == "primary" for pr in r.parts]
    dots = [line for line in ax.lines if line.get_marker() == "o"]
    for pr, dot in zip(items, dots):
        better = pr.row["diff"] > 0 if cl.CLAIM_METRICS[pr.part.metric].higher_is_better else pr.row["diff"] < 0
        assert (dot.get_xdata()[0] > 0) == better, pr.part
    assert len(figures.forest_figure(primary).axes) == 1  # without C8 data


def _long():
    rows = []
    for alt, affected in (("default", True), ("alt", False)):
        for claim, verdict, part_verdicts in (("C1", "contradicted", "CSN"), ("C7", "not supported", "NNINNS")):
            names = {"C": "contradicted", "S": "supported", "N": "not supported", "I": "inconclusive"}
            metrics = (
                ["cum_reward_1000"] * 3 if claim == "C1" else ["spread_cum_reward_final"] * 3 + ["spread_l1_final"] * 3
            )
            for k, (code, metric) in enumerate(zip(part_verdicts, metrics)):
                rows.append(
                    {
                        "alternative": alt,
                        "claim": claim,
                        "variant": "bbn",
                        "claim_verdict": verdict,
                        "verdict": names[code],
                        "affected": affected,
                        "metric": metric,
                        "baseline": cl.BASELINES[k % 3],
                    }
                )
    return pd.DataFrame(rows)


def test_verdict_grids_key_their_codes_and_keep_their_text_readable():
    fig = figures.verdict_grid_figure(_long())
    grid, note = fig.axes
    key = " ".join(note.texts[0].get_text().split())  # wrapped to the figure
    assert "S supported, N not supported, I inconclusive, C contradicted" in key
    assert "C1: cum_reward_1000 vs ζ-R-Max, ζ-EB, ε-greedy" in key
    assert "C7: spread_cum_reward_final vs ζ-R-Max, ζ-EB, ε-greedy; then spread_l1_final vs the same" in key
    for t in grid.texts:  # dark cells get white text, pale ones black or dark gray
        cell = "contradicted" if t.get_text() == "CSN" else "not supported"
        affected = t.get_fontweight() == "bold"
        rgba = to_rgba(figures.VERDICT_COLORS[cell], 1.0 if affected else 0.25)
        lum = sum(w * (rgba[3] * c + 1 - rgba[3]) for w, c in zip((0.299, 0.587, 0.114), rgba[:3]))
        ink = np.mean(to_rgb(t.get_color()))
        assert abs(lum - ink) > 0.45, (t.get_text(), t.get_color())
    assert figures.c_map_figure(_long()).axes[1].texts  # the C map has the key too


def test_crossval_figure_is_titled_and_names_agents_as_the_other_figures():
    from bbn.analysis import crossval

    rows = []
    for variant in ("re23", "default"):
        for a in crossval.BASELINES:
            rows.append(
                {
                    "variant": variant,
                    "agent": a,
                    "ours": 900.0,
                    "ours_se": 10.0,
                    "ours_n": 20,
                    "re23": 880.0,
                    "re23_se": 12.0,
                    "re23_n": 20,
                    "verdict": "agrees",
                }
            )
    table = pd.DataFrame(rows).set_index(["variant", "agent"])
    fig = figures.crossval_figure(table)
    title = fig._suptitle.get_text()
    assert "Stationary_-1_1" in title and "mean ± 95% CI" in title and "20 runs" in title
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["ζ-R-Max", "ζ-EB", "R-Max", "BEB", "ε-greedy"]
