"""End-to-end: ``launch.py`` in subprocesses, as a user runs it (the ``smoke`` preset)."""

from __future__ import annotations

import csv
import signal
import subprocess
import time
from pathlib import Path

import pytest
import torch
from conftest import launch, ok, start_launch
from omegaconf import OmegaConf

from physdreamer.runs.checkpoint import read_checkpoint


def metric_values(run: Path) -> list[tuple[str, str, str, str]]:
    with open(run / "metrics.csv", newline="") as f:
        return [(r["step"], r["updates"], r["name"], r["value"]) for r in csv.DictReader(f)]


def metric_rows(run: Path) -> list[tuple[str, str, str]]:
    return [row[:3] for row in metric_values(run)]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("smoke") / "run"
    ok(launch("experiment=smoke", f"hydra.run.dir={run}"))
    return run


def test_smoke_training_writes_the_run_folder(smoke_run: Path):
    for name in (
        "metrics.csv",
        "checkpoint.pt",
        ".hydra/config.yaml",
        "plots/learning_curves.png",
        "plots/proprio_prediction.png",
    ):
        assert (smoke_run / name).is_file(), name
    names = {name for _, _, name in metric_rows(smoke_run)}
    assert {"eval/reward_distance_mean", "eval/reward_velocity_q10"} <= names
    assert any(n.startswith("train/loss") for n in names)
    collected = [(int(step), float(value)) for step, _, name, value in metric_values(smoke_run)
                 if name == "collect/reward_velocity"]
    assert [step for step, _ in collected] == [500, 1000]  # one row per collected episode
    assert all(-0.625 <= value <= 1.0 for _, value in collected)  # the velocity reward's range
    assert list((smoke_run / "eval").glob("step_*.npz"))
    counters = read_checkpoint(smoke_run / "checkpoint.pt")["counters"]
    assert counters["env_steps"] == 1000


def test_no_evaluation_before_the_first_update_and_each_logs_where_the_time_went(tmp_path):
    # two prefill episodes (no update after the first), then an episode of 4 updates, an
    # evaluation owed after each: the untrained agent is evaluated once, at step 0
    run = tmp_path / "run"
    ok(launch("experiment=smoke", "train.prefill_episodes=2", "train.env_steps=1500",
              "train.plots=false", f"hydra.run.dir={run}"))
    evals = sorted({int(step) for step, _, name, _ in metric_values(run)
                    if name == "eval/reward_distance_mean"})
    assert evals == [0, 1000, 1500]
    assert sorted(p.name for p in (run / "eval").glob("step_*.npz")) == [
        "step_000000.npz", "step_001000.npz", "step_001500.npz"]
    rows = {name: float(value) for step, _, name, value in metric_values(run) if step == "1500"}
    phases = ("collect", "update", "sample", "evaluate", "checkpoint")
    shares = [rows[f"time/{phase}_share"] for phase in phases]
    # time/wall_s counts whole seconds, so the shares of a run this short may sum past 1 by
    # up to 1 s / wall_s
    assert all(0 < share < 1 for share in shares)
    assert sum(shares) <= 1.05 + 1.0 / rows["time/wall_s"]
    for phase in phases:
        assert rows[f"time/{phase}_s"] == pytest.approx(
            rows[f"time/{phase}_share"] * rows["time/wall_s"], rel=0.05, abs=1.0)
    # the coverage diagnostic: a share per collection and of the replay so far
    collected = [float(v) for _, _, name, v in metric_values(run)
                 if name == "collect/cruising_share"]
    replay = [float(v) for _, _, name, v in metric_values(run) if name == "replay/cruising_share"]
    assert len(collected) == len(replay) == 3 and all(0 <= v <= 1 for v in collected + replay)
    assert replay[-1] == pytest.approx(sum(collected) / 3, rel=1e-4)


def test_eval_mode_on_a_run_folder(smoke_run: Path):
    ok(
        launch(
            "mode=eval",
            f"run_dir={smoke_run}",
            "perturbation=damping_x2",
            "eval.episodes=1",
            "eval.max_steps=60",
            "eval.warmup=10",
            f"hydra.run.dir={smoke_run}/eval_job",
        )
    )
    assert (smoke_run / "eval" / "eval_damping_x2.json").is_file()
    assert (smoke_run / "plots" / "eval_damping_x2_boxplot.png").is_file()


def test_eval_mode_rejects_a_folder_that_is_not_a_run(tmp_path: Path):
    result = launch("mode=eval", f"run_dir={tmp_path}", f"hydra.run.dir={tmp_path}/job")
    assert result.returncode != 0
    assert "not a physdreamer run folder" in result.stderr


@pytest.mark.parametrize("launcher", ["basic", "joblib"])
def test_multirun_two_jobs(tmp_path: Path, launcher: str):
    ok(
        launch(
            "-m",
            f"hydra/launcher={launcher}",
            "experiment=smoke",
            "seed=0,1",
            "train.env_steps=500",
            "train.plots=false",
            f"hydra.sweep.dir={tmp_path}",
            timeout=400,
        )
    )
    runs = sorted(p for p in tmp_path.iterdir() if p.is_dir() and (p / "checkpoint.pt").exists())
    assert len(runs) == 2


def test_sigkill_then_resume_continues_counters_and_replay(tmp_path: Path):
    run = tmp_path / "run"
    args = [
        "experiment=smoke",
        "train.env_steps=1500",
        "train.plots=false",
        "eval.episodes=1",
        f"hydra.run.dir={run}",
    ]
    proc = start_launch(*args)
    ckpt = run / "checkpoint.pt"
    deadline = time.monotonic() + 150
    while time.monotonic() < deadline and proc.poll() is None:
        if ckpt.exists() and read_checkpoint(ckpt)["counters"]["env_steps"] >= 500:
            break
        time.sleep(0.5)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed = read_checkpoint(ckpt)["counters"]
    ok(launch(*args, f"resume={run}"))
    final = read_checkpoint(ckpt)["counters"]
    assert final["env_steps"] == 1500 > killed["env_steps"]
    assert final["episodes"] == 3
    rows = metric_rows(run)
    assert len(rows) == len(set(rows)), "metrics duplicated after resume"


def test_sigterm_writes_a_checkpoint_before_exiting(tmp_path: Path):
    run = tmp_path / "run"
    proc = start_launch(
        "experiment=smoke",
        "train.env_steps=20000",
        "train.checkpoint_every_updates=100000",
        f"hydra.run.dir={run}",
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 150
    # the replay's memmaps appear with the first stored steps (a SIGTERM before them: test_
    # reliability's test_a_sigterm_before_the_first_steps_are_stored_...)
    while time.monotonic() < deadline and not (run / "replay" / "storage").exists():
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143 and "SIGTERM" in err, err[-2000:]
    assert read_checkpoint(run / "checkpoint.pt")["counters"]["env_steps"] >= 500


@pytest.mark.parametrize(
    "args, message",
    [
        (["robot=hersn"], "Could not find 'robot/hersn'"),
        (["train.batch_size=many"], "train.batch_size"),
        (["pretrain.weight_average=1.0"], "pretrain.weight_average must be in [0, 1)"),
        (["dynamics=frozen"], "dynamics=frozen needs dynamics.checkpoint"),
        (["mode=transfer", "transfer=heron_to_husky"], "transfer.source_run"),
        (["dynamics=frozen", "dynamics.checkpoint=/nonexistent/dynamics.pt"], "/nonexistent"),
        (
            ["mode=transfer", "transfer=heron_to_husky", "transfer.source_run=x",
             "dynamics=frozen", "dynamics.checkpoint=pretrain"],
            "pretrains the frozen slot inside a training run",
        ),
    ],
)
def test_bad_config_exits_non_zero_naming_the_problem(tmp_path, args, message):
    result = launch(*args, f"hydra.run.dir={tmp_path}/run")
    assert result.returncode != 0
    assert message in result.stdout + result.stderr


def test_frozen_slot_pretrained_in_the_training_run(tmp_path: Path):
    """``dynamics.checkpoint=pretrain``: the run pretrains its slot in ``dynamics/`` first
    (open loop, frozen.yaml's ``pretrain``) and logs the pretraining's wall time; ``resume=``
    alone (of a run on another slot than the default's) takes the run's slot and does not
    pretrain again; ``mode=eval`` rebuilds it."""
    run = tmp_path / "run"
    args = ("experiment=smoke", "dynamics=frozen", "dynamics.checkpoint=pretrain")
    first = ok(launch(*args, "train.env_steps=500", f"hydra.run.dir={run}"))
    dyn = run / "dynamics" / "dynamics.pt"
    assert dyn.is_file() and "pretraining the heron's dynamics" in first.stdout
    metrics = metric_values(run / "dynamics")
    walls = [v for _, _, name, v in metrics if name == "time/wall_s"]
    assert len(walls) == 1 and float(walls[0]) >= 0
    assert any(name == "train/loss_dyn_overshoot" for _, _, name, _ in metrics)
    assert torch.load(dyn, weights_only=True)["config"]["proprio_std"] == 0.3
    stamp = dyn.stat().st_mtime_ns
    again = ok(launch(f"resume={run}", "train.env_steps=1000"))
    assert "pretrained, skipped" in again.stdout and dyn.stat().st_mtime_ns == stamp
    assert read_checkpoint(run / "checkpoint.pt")["counters"]["env_steps"] == 1000
    ok(launch("mode=eval", f"run_dir={run}", "experiment=smoke", f"hydra.run.dir={tmp_path}/e"))
    assert (run / "eval" / "eval_nominal.json").is_file()


def test_pretrain_frozen_transfer_chain(tmp_path: Path, smoke_run: Path):
    """pretrain_dynamics on the Husky → frozen Husky dynamics → offline transfer from the Heron
    smoke run; also a frozen checkpoint of the wrong robot is refused."""
    pre = tmp_path / "pre"
    ok(launch("mode=pretrain_dynamics", "robot=husky", "experiment=smoke", f"hydra.run.dir={pre}"))
    dyn = pre / "dynamics.pt"
    assert dyn.is_file() and (pre / "plots" / "proprio_prediction.png").is_file()
    wrong = launch(
        "experiment=smoke",
        "robot=heron",
        "dynamics=frozen",
        f"dynamics.checkpoint={dyn}",
        f"hydra.run.dir={tmp_path}/wrong",
    )
    assert wrong.returncode != 0 and "husky" in wrong.stderr
    out = tmp_path / "transfer"
    ok(
        launch(
            "experiment=smoke",
            "mode=transfer",
            "transfer=heron_to_husky",
            "robot=husky",
            "dynamics=frozen",
            f"dynamics.checkpoint={dyn}",
            f"transfer.source_run={smoke_run}",
            f"transfer.online_run={smoke_run}",
            f"hydra.run.dir={out}",
        )
    )
    assert (out / "plots" / "transfer_boxplot.png").is_file()
    assert (out / "eval" / "transfer.npz").is_file()
    no_replay = tmp_path / "no_replay"
    (no_replay / ".hydra").mkdir(parents=True)
    (no_replay / ".hydra" / "config.yaml").write_text(
        (smoke_run / ".hydra/config.yaml").read_text()
    )
    bad = launch(
        "experiment=smoke",
        "mode=transfer",
        "transfer=heron_to_husky",
        "robot=husky",
        "dynamics=analytic",
        f"transfer.source_run={no_replay}",
        f"hydra.run.dir={tmp_path}/bad",
    )
    assert bad.returncode != 0 and "has no replay" in bad.stderr
    source_repeat = OmegaConf.load(smoke_run / ".hydra/config.yaml").agent.model.action_repeat
    other = launch(
        "experiment=smoke",
        "mode=transfer",
        "transfer=heron_to_husky",
        "robot=husky",
        "dynamics=analytic",
        f"agent.model.action_repeat={5 if source_repeat == 1 else 1}",
        f"transfer.source_run={smoke_run}",
        f"hydra.run.dir={tmp_path}/other_repeat",
    )
    assert other.returncode != 0 and "must share the step" in other.stderr


def test_model_warmup_trains_the_models_alone_before_the_first_full_update(tmp_path):
    # one prefill episode, then 3 warm-up updates and 4 full ones; another episode, 4 more
    run = tmp_path / "run"
    ok(launch("experiment=smoke", "train.model_warmup_updates=3", "train.plots=false",
              f"hydra.run.dir={run}"))
    assert read_checkpoint(run / "checkpoint.pt")["counters"]["warmup_owed"] == 0
    logged = {(int(updates), name) for _, updates, name in metric_rows(run)}
    assert (2, "train/loss_model_reco") in logged and (2, "train/loss_actor") not in logged
    assert {(4, "train/loss_actor"), (10, "train/loss_actor")} <= logged
    assert max(updates for updates, _ in logged) == 11
