"""The figures' words, order and marks (``physdreamer.results.style``) on small synthetic
inputs: human axis labels with units, short group names, the condition and panel order, the
number of seeds, the free-bits floor, the slot's name, fonts of 10 pt and more."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.text  # noqa: E402

from physdreamer.results import curves, plots  # noqa: E402
from physdreamer.results.figures import display_names  # noqa: E402
from physdreamer.results.style import CONDITION_ORDER, metric_label, seeds_note  # noqa: E402
from physdreamer.results.tables import Group  # noqa: E402

GROUPS = ("PhysDreamer", "Dreamer")


@pytest.fixture
def drawn(monkeypatch) -> list:
    """The figures the plot functions save, in order (still open)."""
    figures = []
    save = plots.save_figure

    def keep(fig, path, layout=True):
        figures.append(fig)
        fig.canvas.draw()
        return save(fig, path, layout)

    monkeypatch.setattr(plots, "save_figure", keep)
    monkeypatch.setattr(curves, "save_figure", keep)
    return figures


def texts(fig) -> list[matplotlib.text.Text]:
    return [t for t in fig.findobj(matplotlib.text.Text) if t.get_text() and t.get_visible()]


def legend_texts(fig) -> list[str]:
    return [t.get_text() for leg in fig.findobj(matplotlib.legend.Legend) for t in leg.get_texts()]


def assert_readable(fig) -> None:
    small = [(t.get_text(), t.get_fontsize()) for t in texts(fig) if t.get_fontsize() < 10]
    assert not small, small


def steps(rng, n: int = 200) -> dict[str, np.ndarray]:
    return {
        "reward_distance": rng.normal(2.0, 0.3, n),
        "reward_velocity": np.full(n, 0.75),  # no spread: a box collapsed to a line
    }


def test_metric_labels_are_words_with_units():
    assert metric_label("eval/reward_distance_mean") == "r_distance (mean per step)"
    assert metric_label("time/wall_s") == "wall time (min)"
    assert metric_label("train/loss_model_kl") == "KL loss (environment RSSM) (nats)"
    assert seeds_note({"a": 3, "b": 3}) == "n = 3 seeds"
    assert seeds_note({"a": 1}) == "n = 1 seed"


def test_fig5_groups_are_named_by_their_step():
    keys = ("mode", "robot", "dynamics", "transfer", "dynamics.model.robot")
    values = {
        ("eval", "husky", "analytic", "none", "heron"): "direct",
        ("train", "husky", "analytic", "none", "husky"): "online",
        ("transfer", "husky", "analytic", "heron_to_husky", "husky"): "transfer (analytic)",
        ("transfer", "husky", "frozen", "heron_to_husky", "husky"): "transfer (frozen)",
    }
    groups = {Path(str(i)): Group("physdreamer", dict(zip(keys, v, strict=True)))
              for i, v in enumerate(values)}
    names = display_names(groups)
    assert sorted(names.values()) == sorted(values.values())
    assert display_names({Path("a"): Group("physdreamer"), Path("b"): Group("dreamer")}) == {
        "physdreamer": "PhysDreamer",
        "dreamer": "Dreamer",
    }


def test_robustness_figure_has_human_labels_the_condition_order_and_the_seeds(
    drawn, tmp_path: Path
):
    rng = np.random.default_rng(0)
    data = {c: {g: steps(rng) for g in GROUPS} for c in CONDITION_ORDER}
    data["damping_x2_current"]["Dreamer"]["reward_distance"][:40] = -60.0  # a far whisker
    plots.robustness_boxplot(data, tmp_path / "f4.png", seeds="n = 3 seeds")
    (fig,) = drawn
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == ["r_distance (per step)", "r_velocity (per step)"]
    for ax in axes:
        ticks = [t.get_text() for t in ax.get_xticklabels()]
        assert ticks == ["nominal", "damping ×2", "current", "damping ×2 + current"]
    assert "n = 3 seeds" in fig._suptitle.get_text()
    assert legend_texts(fig) == list(GROUPS)
    # the clipped whisker is marked and said; the collapsed boxes have a median marker each
    title = fig.legends[0].get_title().get_text()
    assert "clipped" in title and "Dreamer, damping ×2 + current" in title
    assert axes[0].get_ylim()[0] > -60
    diamonds = [ln for ln in axes[1].get_lines() if ln.get_marker() == "D"]
    assert len(diamonds) == len(CONDITION_ORDER) * len(GROUPS)
    assert_readable(fig)


def test_transfer_figure_has_tick_labels_step_names_and_distance_first(drawn, tmp_path: Path):
    rng = np.random.default_rng(1)
    names = ["online", "transfer (analytic)", "transfer (frozen)", "direct"]
    shore = np.stack([np.cos(t := np.linspace(0, 6.2, 50)), np.sin(t)], 1) * 40
    poses = {n: np.zeros((1, 10, 3)) for n in names}
    plots.transfer_figure({n: steps(rng) for n in names}, poses, shore, shore * 0.75,
                          tmp_path / "f5.png", seeds="n = 1 seed")
    (fig,) = drawn
    boxes = fig.axes[:2]
    assert [a.get_ylabel() for a in boxes] == ["r_distance (per step)", "r_velocity (per step)"]
    for ax in boxes:
        assert [t.get_text() for t in ax.get_xticklabels()] == names
    assert legend_texts(fig) == names
    assert "n = 1 seed" in fig._suptitle.get_text()
    assert_readable(fig)


def test_learning_curves_are_grouped_labelled_and_draw_the_free_bits_floor(
    drawn, tmp_path: Path
):
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text("agent:\n  model:\n    free_nats_env: 1.0\n")
    rows = ["step,updates,name,value"]
    for i in range(1, 4):
        for name in ("loss_model_kl", "kl_env", "loss_model_reco", "loss_actor", "loss_value",
                     "grad_norm_model", "grad_norm_actor"):
            rows.append(f"{1000 * i},{100 * i},train/{name},{1.0 + i}")
        for name in ("eval/reward_distance_mean", "eval/reward_velocity_mean", "time/wall_s",
                     "eval/reward_distance_worst"):
            rows.append(f"{1000 * i},{100 * i},{name},{0.5 * i}")
    (run / "metrics.csv").write_text("\n".join(rows) + "\n")
    curves.learning_curves(run / "metrics.csv", tmp_path / "lc.png")
    (fig,) = drawn
    headings = [s._suptitle.get_text() for s in fig.subfigs]
    assert headings == ["world model", "actor-critic", "evaluation",
                        "collection / diagnostics", "time"]
    shown = [a for a in fig.get_axes() if a.axison]
    assert all(a.get_ylabel() and a.get_title() for a in shown)
    raw = ("/", "loss_", "kl_", "grad_norm", "wall_s")
    assert not [a.get_title() for a in shown if any(r in a.get_title() for r in raw)]
    ylabels = {a.get_title(): a.get_ylabel() for a in shown}
    assert ylabels["evaluation r_distance"] == "r_distance (mean per step)"
    (distance,) = [a for a in shown if a.get_title() == "evaluation r_distance"]
    assert [t.get_text() for t in distance.get_legend().get_texts()] == [
        "evaluation (mean, q10-q90)", "its worst episode (mean)"]
    assert ylabels["wall time"] == "wall time (min)"
    (kl,) = [a for a in shown if a.get_title() == "KL (environment RSSM)"]
    assert "free-bits floor" in [t.get_text() for t in kl.get_legend().get_texts()]
    floors = [ln for ln in kl.get_lines() if ln.get_linestyle() == "--"]
    assert floors and set(floors[0].get_ydata()) == {1.0}
    assert_readable(fig)


def test_learning_curves_leave_the_floor_out_without_a_config(drawn, tmp_path: Path):
    (tmp_path / "metrics.csv").write_text(
        "step,updates,name,value\n0,1,train/loss_model_kl,3.0\n0,2,train/loss_model_kl,3.0\n"
    )
    curves.learning_curves(tmp_path / "metrics.csv", tmp_path / "lc.png")
    (fig,) = drawn
    (ax,) = [a for a in fig.get_axes() if a.axison]
    assert not [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]


def test_proprio_prediction_names_its_slot(drawn, tmp_path: Path):
    rng = np.random.default_rng(2)
    plots.proprio_prediction(rng.normal(size=(5, 3)), rng.normal(size=(10, 3)),
                             rng.normal(size=(10, 3)), tmp_path / "p.png", slot="frozen")
    (fig,) = drawn
    assert "slot: frozen" in fig._suptitle.get_text()
    assert [a.get_ylabel() for a in fig.axes] == [
        "forward u (m/s)", "lateral v (m/s)", "angular r (rad/s)"
    ]
    assert_readable(fig)
