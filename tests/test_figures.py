"""The figure presets end to end through ``launch.py``, at smoke size: Fig. 4 (train on nominal,
evaluate under each condition; a killed member resumes, a rerun skips what is done), ``mode=eval``
under overridden perturbation values, Fig. 5 (source, online, offline transfers, direct
application, all in one folder that ``mode=report`` draws)."""

from __future__ import annotations

import csv
import math
import os
import shutil
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import compose_cfg, launch, ok, start_launch
from omegaconf import OmegaConf

from envs.lakes import evaluation_lake
from physdreamer.config import condition, condition_name, validate
from physdreamer.results.folders import read_metrics
from physdreamer.runs.checkpoint import read_checkpoint

CONDITIONS = ("nominal", "damping_x2", "current", "damping_x2_current")  # the preset's
#: smoke sizes, one thread, a 60-step evaluation, no Fig. 2 in the report
SMALL = (
    "train.replay_capacity=2000",
    "eval.max_steps=60",
    "threads=1",
    "progress=false",
    "train.plots=false",
    "report.prediction=false",
)
#: Fig. 4 with one agent and two seeds of two episodes each
FIG4 = (
    "experiment=[fig4_robustness,smoke]",
    "hydra.sweeper.params.agent=physdreamer",
    "hydra.sweeper.params.seed='0,1'",
    "train.env_steps=1000",
    *SMALL,
)


def launched(*args: str, timeout: float = 300) -> str:
    """``launch.py args`` to completion, asserted to succeed; its stdout + stderr."""
    result = ok(launch(*args, timeout=timeout))
    return result.stdout + result.stderr


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def stamps(folder: Path, pattern: str) -> dict[str, int]:
    """``mtime_ns`` of every file under ``folder`` matching ``pattern``."""
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in sorted(folder.rglob(pattern))}


def counters(run: Path) -> dict[str, int]:
    return read_checkpoint(run / "checkpoint.pt")["counters"]


def kill_after_first_episode(args: tuple[str, ...], run: Path) -> dict[str, int]:
    """Start ``launch.py args``; SIGKILL it (its whole process group) once ``run`` has a
    checkpoint of at least one episode; return that checkpoint's counters."""
    proc = start_launch(*args)
    deadline = time.monotonic() + 150
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if counters(run)["env_steps"] >= 500:
                    break
            except (FileNotFoundError, ValueError, KeyError, EOFError, RuntimeError):
                pass  # no checkpoint yet
            time.sleep(0.05)
        assert proc.poll() is None, "the member ended before it could be killed"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    return counters(run)


@pytest.fixture(scope="module")
def fig4(tmp_path_factory) -> tuple[Path, dict[str, int], str]:
    """The Fig. 4 preset killed (SIGKILL) during seed 0's training, then rerun to the end: the
    folder, the killed checkpoint's counters and the rerun's output."""
    folder = tmp_path_factory.mktemp("fig4") / "multirun"
    args = (*FIG4, f"hydra.sweep.dir={folder}")
    killed = kill_after_first_episode(args, folder / "physdreamer_s0")
    return folder, killed, launched(*args)


def test_fig4_trains_on_nominal_and_evaluates_every_condition(fig4):
    folder, _, output = fig4
    assert sorted(p.name for p in folder.iterdir() if p.is_dir()) == [
        "physdreamer_s0",
        "physdreamer_s1",
    ]
    for seed in (0, 1):
        run = folder / f"physdreamer_s{seed}"
        config = OmegaConf.load(run / ".hydra" / "config.yaml")
        assert config.perturbation.name == "nominal" and config.dynamics.name == "analytic"
        assert config.agent.model.actor == "bounded_normal"  # the default preset's agent
        assert config.agent.model.env_deter == 16  # at smoke size
        final = counters(run)
        assert (final["env_steps"], final["episodes"]) == (1000, 2)
        assert final["updates_owed"] == final["eval_owed"] == 0
        for c in CONDITIONS:
            settings = OmegaConf.load(run / "eval" / f"eval_{c}.settings.yaml")
            assert settings.condition == settings.perturbation.name == c
            assert (run / "eval" / f"eval_{c}.npz").is_file()
    damped = OmegaConf.load(run / "eval" / "eval_damping_x2_current.settings.yaml")
    assert (damped.perturbation.damping_scale, damped.perturbation.current_speed) == (2.0, 0.4)
    # the report ran at the end of the multirun: every seed under every condition
    table = rows(folder / "results.csv")
    cells = {(r["group"], r["condition"], r["seed"]) for r in table if r["metric"] == "reward"}
    assert cells == {("physdreamer", c, s) for c in CONDITIONS for s in ("0", "1", "all")}
    assert (folder / "fig4_robustness.png").is_file()
    assert "| group | nominal | damping_x2 | current | damping_x2_current |" in output


def test_fig4_member_killed_during_training_resumes_to_the_end(fig4):
    folder, killed, output = fig4
    run = folder / "physdreamer_s0"
    assert 500 <= killed["env_steps"] < 1000
    assert f"resumed {run} at {killed['env_steps']} env steps" in output
    assert f"resumed {folder / 'physdreamer_s1'}" not in output  # seed 1 had not started
    metrics = read_metrics(run / "metrics.csv")
    keys = [(m["step"], m["updates"], m["name"]) for m in metrics]
    assert len(keys) == len(set(keys)), "metrics duplicated by the resume"
    evals = [m["step"] for m in metrics if m["name"] == "eval/reward_distance_mean"]
    assert evals == [0, 500, 1000]


def test_fig4_rerun_skips_finished_trainings_and_evaluations(fig4):
    folder, _, _ = fig4
    before = stamps(folder, "checkpoint.pt") | stamps(folder, "eval_*")
    steps = {s: counters(folder / f"physdreamer_s{s}") for s in (0, 1)}
    output = launched(*FIG4, f"hydra.sweep.dir={folder}")
    for seed in (0, 1):
        run = folder / f"physdreamer_s{seed}"
        assert f"{run}: training finished (1000 env steps)" in output
        for c in CONDITIONS:
            assert f"{run}: {c} evaluated, skipped" in output
        assert counters(run) == steps[seed]
    assert "resumed" not in output and "evaluated under" not in output
    assert stamps(folder, "checkpoint.pt") | stamps(folder, "eval_*") == before
    # the checkpoints, and per seed 4 conditions x (npz, settings, json, 2 plots)
    assert len(before) == 2 + 2 * 4 * 5
    assert (folder / "results.md").is_file()


def test_fig4_rerun_under_another_preset_refuses_its_trained_members(fig4, tmp_path: Path):
    """A preset changed since the members were trained (a learning rate: no shape changes) is
    not taken for finished, nor continued: the member fails naming the key, untouched."""
    folder = tmp_path / "multirun"
    shutil.copytree(fig4[0], folder)
    before = stamps(folder, "checkpoint.pt")
    result = launch(*FIG4, f"hydra.sweep.dir={folder}", "learner.actor_lr=1e-4")
    said = result.stdout + result.stderr
    assert result.returncode != 0, said[-4000:]
    assert "was trained with other settings: learner.actor_lr=0.0001" in said
    assert "training finished" not in said
    assert stamps(folder, "checkpoint.pt") == before


def test_eval_under_overridden_values_writes_distinct_conditions(fig4, tmp_path: Path):
    run = tmp_path / "run"
    shutil.copytree(fig4[0] / "physdreamer_s0", run, ignore=shutil.ignore_patterns("replay"))
    named = (run / "eval" / "eval_damping_x2.json").stat().st_mtime_ns
    common = ("mode=eval", f"run_dir={run}", "perturbation=damping_x2", *SMALL)
    launched(*common, "perturbation.damping_scale=3.0", f"hydra.run.dir={tmp_path}/job1")
    launched(
        *common,
        "perturbation.damping_scale=4.0",
        "perturbation.current_speed=0.3",
        "perturbation.current_direction=1.5",
        f"hydra.run.dir={tmp_path}/job2",
    )
    three = "damping_x2[damping_scale=3.0]"
    four = "damping_x2[damping_scale=4.0,current_speed=0.3,current_direction=1.5]"
    for name, scale in ((three, 3.0), (four, 4.0)):
        settings = OmegaConf.load(run / "eval" / f"eval_{name}.settings.yaml")
        assert settings.condition == name and settings.perturbation.damping_scale == scale
        assert (run / "eval" / f"eval_{name}.json").is_file()
        assert (run / "eval" / f"eval_{name}.npz").is_file()
    assert (run / "eval" / "eval_damping_x2.json").stat().st_mtime_ns == named  # not overwritten
    launched("mode=report", f"report.dir={run}", *SMALL, f"hydra.run.dir={tmp_path}/job3")
    conditions = {r["condition"] for r in rows(run / "results.csv")}
    assert conditions == {*CONDITIONS, three, four}


def test_condition_names_follow_the_values():
    assert condition_name(condition("damping_x2")) == "damping_x2"
    assert condition_name(condition({"name": "current", "current_speed": 0.4})) == "current"
    changed = condition({"name": "current", "current_speed": 0.8, "laser_noise": 0.1})
    assert condition_name(changed) == "current[current_speed=0.8,laser_noise=0.1]"
    assert condition_name(condition({"name": "calm_lake"})) == "calm_lake"  # no such option
    assert condition_name(condition("sensor_noise")) == "sensor_noise"


def test_an_unknown_condition_fails_at_start_naming_the_options():
    cfg = compose_cfg("eval.conditions=[nominal,dampng_x2]")
    with pytest.raises(ValueError, match=r"eval.conditions: no perturbation option 'dampng_x2'"):
        validate(cfg)


def test_fig5_preset_leaves_one_folder_the_report_draws(tmp_path: Path):
    folder = tmp_path / "multirun"
    args = (
        "experiment=[fig5_transfer,smoke]",
        "hydra.sweeper.params.seed=0",
        "train.env_steps=1000",
        *SMALL,
        f"hydra.sweep.dir={folder}",
    )
    output = launched(*args)
    root = folder / "s0"
    steps = ("source", "online", "transfer_analytic", "dynamics", "transfer_frozen", "direct")
    assert {p.name for p in root.iterdir() if p.is_dir()} == {".hydra", *steps}
    source = OmegaConf.load(root / "source" / ".hydra" / "config.yaml")
    online = OmegaConf.load(root / "online" / ".hydra" / "config.yaml")
    assert (source.robot.name, online.robot.name) == ("heron", "husky")
    assert source.robot.n_beams == online.robot.n_beams == 64
    online_updates = read_checkpoint(root / "online" / "checkpoint.pt")["optimizers"]["learner"]
    assert online_updates["num_updates"] == 8  # 2 episodes x 4 (smoke), prefill included
    for transfer in ("transfer_analytic", "transfer_frozen"):
        assert counters(root / transfer)["updates"] == online_updates["num_updates"]
        assert (root / transfer / "eval" / "transfer.npz").is_file()
    frozen = OmegaConf.load(root / "transfer_frozen" / ".hydra" / "config.yaml")
    assert frozen.dynamics.checkpoint == str(root / "dynamics" / "dynamics.pt")
    direct = OmegaConf.load(root / "direct" / ".hydra" / "config.yaml")
    assert (direct.robot.name, direct.dynamics.model.robot) == ("husky", "heron")
    assert (root / "direct" / "eval" / "eval_nominal.npz").is_file()
    assert "every step done" in output
    # Fig. 5c: each compared agent once more, from 12 m of line before the hairpin
    lake = evaluation_lake()
    start = lake.spawn_pose(np.random.default_rng(), 0.0, lake.sharpest_turn_arc - 12.0)
    for step in ("online", "transfer_analytic", "transfer_frozen", "direct"):
        with np.load(root / step / "eval" / "hairpin.npz") as hairpin:
            assert hairpin["pose"].shape == (1, 60, 3)
            assert math.dist(hairpin["pose"][0, 0, :2], start[:2]) < 0.5
    # one group per step on the husky, the heron source besides
    table = rows(folder / "results.csv")
    groups = {r["group"] for r in table}
    assert len(groups) == 5 and all(r["condition"] == "nominal" for r in table)
    by_mode = {(r["mode"], r["robot"], r["dynamics"]) for r in table}
    assert by_mode == {
        ("train", "heron", "analytic"),
        ("train", "husky", "analytic"),
        ("transfer", "husky", "analytic"),
        ("transfer", "husky", "frozen"),
        ("eval", "husky", "analytic"),
    }
    # a rerun skips every step; mode=report over the folder draws Fig. 5
    before = stamps(root, "checkpoint.pt") | stamps(root, "*.npz") | stamps(root, "dynamics.pt")
    again = launched(*args)
    for step in ("source", "online"):
        assert f"{root / step}: training finished, skipped" in again
    for step in ("transfer_analytic", "transfer_frozen"):
        assert f"{root / step}: transfer done, skipped" in again
    assert f"{root / 'dynamics' / 'dynamics.pt'}: pretrained, skipped" in again
    assert f"{root / 'direct'}: evaluated, skipped" in again
    assert again.count("hairpin episode there, skipped") == 4
    after = stamps(root, "checkpoint.pt") | stamps(root, "*.npz") | stamps(root, "dynamics.pt")
    assert after == before
    # another lead: the hairpin episodes alone are done again
    moved = launched(*args, "transfer_comparison.hairpin_lead=8")
    assert moved.count("hairpin episode, spawned 8.0 m before the turn") == 4
    assert f"{root / 'online'}: training finished, skipped" in moved
    (folder / "fig5_transfer.png").unlink()
    launched("mode=report", f"report.dir={folder}", *SMALL, f"hydra.run.dir={tmp_path}/report")
    assert (folder / "fig5_transfer.png").is_file()
    hairpins = (folder / "results.md").read_text().split("## Hairpin episodes")[1]
    assert sum(line.startswith("| physdreamer[") for line in hairpins.splitlines()) == 4


@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["workstation", "submitit_local"])
def test_fig4_with_parallel_launchers_runs_and_skips(tmp_path: Path, launcher: str):
    """joblib (each member its own process) and submitit: the preset runs and a rerun skips."""
    args = (
        "experiment=[fig4_robustness,smoke]",
        f"hydra/launcher={launcher}",
        "hydra.sweeper.params.seed=0",
        "train.env_steps=500",
        "eval.conditions=[nominal,damping_x2]",
        *SMALL,
        f"hydra.sweep.dir={tmp_path}",
    )
    launched(*args, timeout=600)
    runs = [tmp_path / "physdreamer_s0", tmp_path / "dreamer_s0"]
    for run in runs:
        assert counters(run)["env_steps"] == 500
        assert (run / "eval" / "eval_damping_x2.json").is_file()
    before = stamps(tmp_path, "checkpoint.pt") | stamps(tmp_path, "eval_*")
    launched(*args, timeout=600)  # (submitit keeps the members' output in .submitit/)
    assert stamps(tmp_path, "checkpoint.pt") | stamps(tmp_path, "eval_*") == before
    assert {r["group"] for r in rows(tmp_path / "results.csv")} == {"physdreamer", "dreamer"}
