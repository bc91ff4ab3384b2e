"""The console: the run folder at start, progress lines without a TTY, the summary at the end."""

from __future__ import annotations

from pathlib import Path

from conftest import launch, ok

from physdreamer.results.folders import read_metrics
from physdreamer.runs import runtime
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
    walls = {int(r["step"]): float(r["value"]) for r in read_metrics(run / "metrics.csv")
             if r["name"] == "time/wall_s"}
    assert 0 in walls and walls[0] <= max(walls.values())  # the untrained agent's evaluation too


def test_the_time_left_follows_the_recent_rate_not_the_average(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(runtime.time, "monotonic", lambda: clock[0])
    bar = runtime.ProgressLines(total=2000, desc="train", every_s=1.0, window=3)
    clock[0] = 1.0
    bar.update(1000)  # a fast prefill: 1,000 steps in 1 s
    for _ in range(3):  # then 10 steps per 10 s
        clock[0] += 10.0
        bar.update(10)
    # at the last 3 reports' rate (20 steps in 20 s) the 970 steps left take 970 s; the
    # average since the start (1,030 steps in 31 s) would say 29 s
    assert bar.line().endswith("0:16:10 left")
