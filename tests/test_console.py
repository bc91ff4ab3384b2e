"""The console: the run folder at start, progress lines without a TTY, the summary at the end."""

from __future__ import annotations

from pathlib import Path

from conftest import launch, ok

from physdreamer.runs.console import competence


def evaluation(step: int, distance: float, velocity: float) -> dict[str, float]:
    return {"step": step, "updates": step // 5, "eval/reward_distance_mean": distance,
            "eval/reward_velocity_mean": velocity}


def test_competence_is_the_first_good_evaluation_every_later_one_keeps():
    evals = [evaluation(0, 0.1, 0.0), evaluation(500, 2.1, 0.85), evaluation(1000, 1.4, 0.9),
             evaluation(1500, 2.2, 0.81), evaluation(2000, 1.6, 0.75)]
    assert competence(evals)["step"] == 1500  # 500 was lost again at 1000 (1.4 < 1.5)
    assert competence(evals[:3]) is None
    assert competence([]) is None


def test_a_run_without_a_tty_prints_its_folder_progress_lines_and_a_summary(tmp_path: Path):
    run = tmp_path / "run"
    out = ok(launch("experiment=smoke", "progress_every_s=0.01", f"hydra.run.dir={run}")).stdout
    lines = out.splitlines()
    assert f"[physdreamer] mode=train, run folder: {run}" in lines[0]
    progress = [line for line in lines if line.startswith("[train] ")]
    assert progress and "/1000 (" in progress[-1] and "updates=" in progress[-1]
    assert "elapsed, ~" in progress[-1] and "left" in progress[-1]
    summary = out[out.index(f"[physdreamer] done: {run}"):]
    assert "final evaluation at 1000 env steps" in summary and "competence" in summary
    assert f"plot: {run / 'plots' / 'learning_curves.png'}" in summary
    assert f"checkpoint: {run / 'checkpoint.pt'}" in summary
