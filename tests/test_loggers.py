"""wandb (offline) and TensorBoard beside metrics.csv: scalars, the evaluations' figures as
images, and a finished run."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import launch, ok


def test_tensorboard_gets_scalars_and_figures(tmp_path: Path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "run"
    ok(launch("experiment=smoke", "logger=tensorboard", f"hydra.run.dir={run}"))
    assert (run / "metrics.csv").is_file()
    events = EventAccumulator(str(run / "tb"), size_guidance={"images": 0}).Reload()
    assert "eval/reward_distance_mean" in events.Tags()["scalars"]
    images = events.Tags()["images"]
    assert "figures/eval_trajectories" in images
    # the run's closing figures, drawn before the logger closes
    assert {"figures/learning_curves", "figures/proprio_prediction"} <= set(images)


def test_wandb_offline_run_is_finished_with_figures(tmp_path: Path):
    run = tmp_path / "run"
    ok(launch("experiment=smoke", "logger=wandb", f"hydra.run.dir={run}"))
    (folder,) = [p for p in (run / "wandb").glob("offline-run-*") if p.is_dir()]
    assert "HandleAbandonedError" not in (folder / "logs" / "debug.log").read_text()
    assert list((folder / "files" / "media" / "images" / "figures").glob("*.png"))
