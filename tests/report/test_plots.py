"""The plotting module: a stable palette, hand-checked bands, byte-identical files."""

import os
import subprocess
import sys

import matplotlib
import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.layout_engine import PlaceHolderLayoutEngine

from bbn.agents import ALL_AGENTS, PAPER_AGENTS
from bbn.report import plots, style, world_plots
from bbn.world.mdp import TabularMDP, policy_iteration


def _arrays(n_agents=2, runs=3, steps=40, changes=(20,)):
    """A tiny experiment file: agent k earns k+1 per step in run 0, errors fall linearly."""
    rng = np.random.default_rng(0)
    agents = list(ALL_AGENTS[:n_agents])
    reward = rng.integers(-1, 2, size=(n_agents, runs, steps)).astype(float)
    err = np.linspace(1.8, 0.2, steps) * np.ones((n_agents, runs, 1))
    evals = np.arange(10, steps + 1, 10)
    return {
        "agents": np.array(agents),
        "reward_ext": reward,
        "reward_int": np.zeros_like(reward),
        "transition_error_l1": err,
        "policy_value_error": rng.random((n_agents, runs, evals.size)),
        "eval_steps": evals,
        "change_steps": np.array(changes, dtype=int),
    }


# --- palette ---------------------------------------------------------------------------------


def test_every_registered_agent_has_a_fixed_style():
    assert set(ALL_AGENTS) <= set(style.AGENT_STYLES)
    labels = {a: plots.agent_style(a).label for a in ALL_AGENTS}
    assert labels == {
        "bbn": "BBN",
        "bbn-ns": "BBN-ns",
        "zeta-rmax": "ζ-R-Max",
        "zeta-eb": "ζ-EB",
        "epsilon-greedy": "ε-greedy",
        "rmax": "R-Max",
        "beb": "BEB",
    }
    # pinned: a changed colour would silently change every committed figure
    assert plots.agent_style("bbn").color == "#D55E00" and plots.agent_style("zeta-rmax").color == "#0072B2"


def test_colours_are_distinct_and_from_okabe_ito():
    colours = [plots.agent_style(a).color for a in ALL_AGENTS]
    assert len(set(colours)) == len(colours)
    assert set(colours) <= set(style.OKABE_ITO.values())
    assert style.OKABE_ITO["yellow"] not in colours  # invisible on white
    rgb = np.array([to_rgb(c) for c in colours])
    gaps = np.linalg.norm(rgb[:, None] - rgb[None], axis=-1)[np.triu_indices(len(colours), 1)]
    assert gaps.min() > 0.15


def test_paper_agents_differ_in_colour_or_line_style():
    styles = [(plots.agent_style(a).color, str(plots.agent_style(a).linestyle)) for a in PAPER_AGENTS]
    assert len(set(s[1] for s in styles)) >= 3  # a second cue in grayscale


def test_unknown_agents_get_a_deterministic_fallback():
    a, b = plots.agent_style("bbn-toy"), plots.agent_style("bbn-toy")
    assert a == b and a.label == "BBN-toy" and plots.agent_style("bbn-ns-toy").label == "BBN-ns-toy"
    assert plots.agent_style("my-agent").label == "my-agent"
    assert a.color not in {s.color for s in style.AGENT_STYLES.values()}
    with pytest.raises(TypeError, match="`agent`"):
        plots.agent_style(3)


# --- bands -----------------------------------------------------------------------------------


def test_mean_band_by_hand():
    # runs 1, 3, 5 and 2, 6, 10: means 3 and 6, sd 2 and 4, t_{0.975, 2} = 4.302653
    mean, low, high = plots.mean_band(np.array([[1.0, 2.0], [3.0, 6.0], [5.0, 10.0]]))
    half = 4.302653 * np.array([2.0, 4.0]) / np.sqrt(3)
    np.testing.assert_allclose(mean, [3.0, 6.0])
    np.testing.assert_allclose(high - mean, half, rtol=1e-6)
    np.testing.assert_allclose(mean - low, half, rtol=1e-6)


def test_mean_band_edge_cases():
    mean, low, high = plots.mean_band([[1.0, 2.0]])  # one run: no band
    assert np.array_equal(mean, low) and np.array_equal(mean, high)
    mean, low, high = plots.mean_band(np.full((4, 3), 7.0))  # no spread: no band, no warning
    assert np.array_equal(low, high)
    narrow = plots.mean_band([[0.0], [1.0], [2.0]], level=0.5)
    wide = plots.mean_band([[0.0], [1.0], [2.0]], level=0.99)
    assert narrow[2][0] < wide[2][0]
    with pytest.raises(ValueError, match="`values`"):
        plots.mean_band(np.zeros(3))
    with pytest.raises(ValueError, match="`level`"):
        plots.mean_band(np.zeros((2, 3)), level=1.0)


def test_curve_band_draws_the_mean_and_the_band():
    with plots.style():
        fig = Figure()
        ax = fig.add_subplot()
        line = plots.curve_band(ax, np.arange(1, 3), np.array([[1.0, 2.0], [3.0, 6.0], [5.0, 10.0]]), "zeta-eb")
    np.testing.assert_allclose(line.get_ydata(), [3.0, 6.0])
    assert line.get_label() == "ζ-EB" and line.get_linestyle() == "-." and line.get_marker() == "^"
    (band,) = ax.collections
    ys = band.get_paths()[0].vertices[:, 1]
    assert ys.max() == pytest.approx(6.0 + 4.302653 * 4 / np.sqrt(3), rel=1e-6)
    with pytest.raises(ValueError, match="`steps`"):
        plots.curve_band(ax, np.arange(3), np.zeros((2, 2)), "bbn")


def test_panels_label_axes_with_units_and_mark_changes():
    arrays = _arrays()
    with plots.style():
        fig = Figure()
        axes = fig.subplots(1, 3)
        lines = plots.cumulative_reward_panel(axes[0], arrays, ["bbn", "bbn-ns"])
        plots.transition_error_panel(axes[1], arrays, ["bbn"])
        plots.policy_value_error_panel(axes[2], arrays, ["bbn"], changes=False)
    np.testing.assert_allclose(lines[0].get_ydata(), np.cumsum(arrays["reward_ext"][0], axis=1).mean(axis=0))
    assert lines[-1].get_label() == "world change (after step 20)"
    assert [ax.get_xlabel() for ax in axes] == ["time step"] * 3
    assert axes[0].get_ylabel() == "cumulative reward"
    assert "L1 transition error" in axes[1].get_ylabel() and "state-action" in axes[1].get_ylabel()
    assert "V^*(s_0) - V^{\\pi}(s_0)" in axes[2].get_ylabel()
    with pytest.raises(ValueError, match="`agents`: 'beb'"):
        plots.cumulative_reward_panel(axes[0], arrays, ["beb"])


def test_mark_changes_without_changes_draws_nothing():
    fig = Figure()
    ax = fig.add_subplot()
    assert plots.mark_changes(ax, []) is None and not ax.lines
    assert plots.mark_changes(ax, [100, 200]).get_label() == "world changes"


def test_curves_figure_validates_its_arguments():
    arrays = _arrays()
    fig = plots.curves_figure(arrays, ["policy_value_error"] * 2, [["bbn"], ["bbn-ns"]], titles=["a", "b"])
    assert len(fig.axes) == 2 and fig.axes[1].get_ylabel() == ""  # shared y axis, labelled once
    for bad, match in [
        (dict(measures=["reward"]), "`measures`"),
        (dict(agents=[["bbn"]]), "`agents`"),
        (dict(titles=["x"]), "`titles`"),
        (dict(legend="inside"), "`legend`"),
    ]:
        kw = {"measures": ["cumulative_reward", "transition_error"], "agents": ["bbn"], **bad}
        with pytest.raises(ValueError, match=match):
            plots.curves_figure(arrays, **kw)


def test_style_leaves_rcparams_alone():
    before = dict(matplotlib.rcParams)
    with plots.style():
        assert matplotlib.rcParams["savefig.dpi"] == 150
    assert dict(matplotlib.rcParams) == before


# --- the world -------------------------------------------------------------------------------


def test_world_figure_draws_every_cell(grid_world):
    policy, V = policy_iteration(grid_world.r_sa, grid_world.P, 0.95)
    fig = world_plots.world_figure(grid_world, policy, V, title="t")
    left, right = fig.axes[:2]
    texts = {t.get_text() for t in right.texts}
    assert {"I", "G"} <= texts and f"{V[0]:.2f}" in texts
    assert world_plots._greedy_path(policy, 0, (5, 5), [14]) == [0, 5, 10, 15, 16, 17, 18, 19, 14]
    with pytest.raises(ValueError, match="layout"):
        world_plots.world_panel(left, TabularMDP(P=grid_world.P, R=grid_world.R))
    with pytest.raises(ValueError, match="`policy`"):
        world_plots.world_panel(left, grid_world, policy[:3])


# --- files -----------------------------------------------------------------------------------


_RENDER = """
import numpy as np
from bbn.report import plots, world_plots
from bbn.world.gridworld import make_gridworld
from bbn.world.mdp import policy_iteration
mdp, _ = make_gridworld(0)
policy, V = policy_iteration(mdp.r_sa, mdp.P, 0.95)
plots.save_figure(world_plots.world_figure(mdp, policy, V, title="world"), OUT, "world")
steps = np.arange(1.0, 41.0)
arrays = {"agents": np.array(["bbn", "bbn-ns"]), "change_steps": np.array([20]),
          "reward_ext": np.sin(steps)[None, None] * np.ones((2, 3, 1)) + np.arange(3.0)[None, :, None],
          "transition_error_l1": 1 / steps * np.ones((2, 3, 1))}
fig = plots.curves_figure(arrays, ["cumulative_reward", "transition_error"], ["bbn", "bbn-ns"], suptitle="curves")
plots.save_figure(fig, OUT, "curves")
"""


def test_save_figure_is_byte_identical_across_runs(tmp_path):
    """This process and a fresh one (another hash seed) write the same bytes; no dates or versions inside."""
    exec(compile(_RENDER, "<render>", "exec"), {"OUT": tmp_path / "0"})
    subprocess.run(
        [sys.executable, "-c", f"OUT = {str(tmp_path / '1')!r}\n" + _RENDER],
        check=True,
        env={**os.environ, "PYTHONHASHSEED": "12345"},
    )
    names = sorted(p.name for p in (tmp_path / "0").iterdir())
    assert names == ["curves.pdf", "curves.png", "world.pdf", "world.png"]
    for name in names:
        first, second = (tmp_path / "0" / name).read_bytes(), (tmp_path / "1" / name).read_bytes()
        assert first == second, name
        assert b"CreationDate" not in first and b"ModDate" not in first
        assert b"Matplotlib" not in first and matplotlib.__version__.encode() not in first


def test_save_figure_leaves_an_identical_file_alone(tmp_path):
    fig = plots.curves_figure(_arrays(), ["transition_error"], ["bbn"])
    paths = plots.save_figure(fig, tmp_path / "figs", "x")
    assert isinstance(fig.get_layout_engine(), (type(None), PlaceHolderLayoutEngine))  # the layout is frozen
    assert set(paths) == {"png", "pdf"} and all(p.is_file() for p in paths.values())
    os.utime(paths["png"], ns=(1, 1))
    plots.save_figure(fig, tmp_path / "figs", "x")
    assert paths["png"].stat().st_mtime_ns == 1  # same bytes: not rewritten
    assert not [p for p in (tmp_path / "figs").iterdir() if p.name.startswith(".")]  # no temporary files left
    with pytest.raises(ValueError, match="`stem`"):
        plots.save_figure(fig, tmp_path, "a/b")
    with pytest.raises(ValueError, match="`formats`"):
        plots.save_figure(fig, tmp_path, "x", formats=("gif",))


# --- grayscale -------------------------------------------------------------------------------


def _gray(fig) -> np.ndarray:
    """`fig` rendered (Agg, 100 dpi) to luminance in [0, 1], as a grayscale print would show it."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    rgb = np.asarray(canvas.buffer_rgba())[..., :3] / 255.0
    return rgb @ np.array([0.299, 0.587, 0.114])


def _ink(gray: np.ndarray) -> np.ndarray:
    return gray < 0.92


def _pattern_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Share of the inked pixels of `a` or `b` that only one of them inks (0: the same shape)."""
    h, w = min(a.shape[0], b.shape[0]), min(a.shape[1], b.shape[1])
    ia, ib = _ink(a[:h, :w]), _ink(b[:h, :w])
    return float((ia ^ ib).sum() / max((ia | ib).sum(), 1))


def test_agents_differ_in_grayscale_on_the_same_curve():
    """Same data for every agent: only the style tells them apart, and in gray it must."""
    steps = np.arange(1, 301)
    values = np.tile(np.sin(steps / 40.0), (3, 1))
    images = {}
    for agent in ALL_AGENTS:
        with plots.style():
            fig = Figure(figsize=(4.0, 1.6), dpi=100)
            ax = fig.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            plots.curve_band(ax, steps, values, agent)
            ax.set_xlim(1, 300)
            ax.set_ylim(-1.3, 1.3)
        images[agent] = _gray(fig)
    for i, a in enumerate(ALL_AGENTS):
        for b in ALL_AGENTS[i + 1 :]:
            assert _pattern_gap(images[a], images[b]) > 0.2, f"{a} and {b} look alike in grayscale"


def test_main_curves_figure_legend_keys_differ_in_grayscale():
    """The cumulative-reward figure of the paper's agents, in gray: every legend key is its own."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = plots.curves_figure(
        _arrays(n_agents=len(ALL_AGENTS)), ["cumulative_reward", "transition_error"], list(PAPER_AGENTS)
    )
    gray = _gray(fig)
    renderer = FigureCanvasAgg(fig).get_renderer()
    legend = fig.legends[0]
    keys = {}
    for handle, text in zip(legend.legend_handles, legend.get_texts()):
        if text.get_text().startswith("world change"):
            continue
        box = handle.get_window_extent(renderer).padded(3)
        top, bottom = int(gray.shape[0] - box.y1), int(gray.shape[0] - box.y0)
        keys[text.get_text()] = gray[max(top, 0) : bottom, max(int(box.x0), 0) : int(box.x1)]
    assert sorted(keys) == sorted(plots.agent_style(a).label for a in PAPER_AGENTS)
    names = list(keys)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert _pattern_gap(keys[a], keys[b]) > 0.15, f"legend keys of {a} and {b} look alike in grayscale"


# --- sweep heat maps for print ---------------------------------------------------------------


def test_heatmap_labels_are_print_sized_with_stated_colour_direction():
    from bbn.analysis import sweep_files, sweep_grid
    from bbn.report import figures

    wanted = [s for s in sweep_grid.default_sweeps() if s.agent == "bbn"]
    if not all(sweep_files.sweep_paths(s.name)[0].is_file() for s in wanted):
        pytest.skip("the committed sweeps are not in data/sweeps")
    fig = figures.heatmap_figure([sweep_files.load_sweep(s) for s in wanted], "bbn", title="BBN: C x gamma, zeta-eb")
    assert fig._suptitle.get_text() == "BBN: C x γ, zeta-eb"
    assert fig.get_figwidth() <= 7.5  # a page's text width: the sizes below are the printed sizes
    texts = [t for t in fig.findobj(matplotlib.text.Text) if t.get_text().strip()]
    assert texts and min(t.get_fontsize() for t in texts) >= 8
    cell_labels = [t for ax in fig.axes for t in ax.texts]
    assert len(cell_labels) >= 3 * 2 * 4  # every cell of every panel
    bars = [ax for ax in fig.axes if "better" in ax.get_xlabel()]
    assert len(bars) == 2 and all("bright" in ax.get_xlabel() for ax in bars)
    assert any("reversed" in ax.get_xlabel() for ax in bars)
    labels = {ax.get_xlabel() for ax in fig.axes} | {ax.get_ylabel() for ax in fig.axes}
    assert "γ" in labels and "gamma" not in labels
