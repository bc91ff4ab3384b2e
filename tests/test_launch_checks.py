"""Launch errors: one line, before anything is written; a refused launch leaves no run folder."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch
from conftest import launch

from physdreamer.agent.precision import bf16_supported

REFUSED = [
    (["+train.env_step=100"], "train.env_step: unknown key 'env_step' in train; accepted:"),
    (["train.env_step=100"], "train.env_step: unknown key 'env_step' in train; accepted:"),
    (["+robot.maxspeed=2"], "robot.maxspeed: unknown key 'maxspeed' in robot; accepted:"),
    (["+eval.lakes=2"], "eval.lakes: unknown key"),
    (["+logger.dir=x"], "logger.dir: unknown key"),
    (["+perturbation.wind=1"], "perturbation.wind: unknown key"),
    (["+dynamics.foo=1"], "dynamics.foo: unknown key"),
    (["+transfer.foo=1"], "transfer.foo: unknown key"),
    (["+learner.foo=1"], "learner.foo: unknown key"),
    (["+pretrain.foo=1"], "pretrain.foo: unknown key"),
    (["+report.foo=1"], "report.foo: unknown key"),
    (["+collector.backend=ray"], "collector.backend: unknown key"),
    (["+agent.model.horizn=5"], "agent.model.horizn: unknown key 'horizn' for agent.model"),
    (["+agent.model.use_proprio=true"], "agent.model: unknown key(s) ['use_proprio']"),
    (["agent.model.horizn=5"], "agent.model.horizn: unknown key 'horizn' for agent.model"),
    (["robot=hersn"], "robot=hersn: Could not find 'robot/hersn'; the options are heron, husky"),
    (["+foo=1"], "foo: unknown key 'foo' in the config; accepted:"),
    (["seed.x=1"], "seed.x: seed is a value"),
    (["train.batch_size=0"], "train.batch_size must be >= 1"),
    (["dynamics=frozen"], "dynamics=frozen needs dynamics.checkpoint"),
    (["learner.precision=fp16"], "learner.precision must be one of ('fp32', 'bf16', 'auto')"),
]
if not torch.cuda.is_available():
    REFUSED.append((["device=cuda"], "device=cuda but no CUDA device is available"))
if not bf16_supported("cpu"):
    REFUSED.append((["learner.precision=bf16"], "learner.precision=bf16 needs a CPU with"))
if importlib.util.find_spec("tensorboard") is None:
    REFUSED.append((["logger=tensorboard"], "pip install 'physdreamer[tensorboard]'"))


@pytest.mark.parametrize("args, message", REFUSED, ids=[" ".join(a) for a, _ in REFUSED])
def test_a_refused_launch_is_one_line_and_leaves_no_run_folder(tmp_path: Path, args, message):
    run = tmp_path / "run"
    result = launch(*args, f"hydra.run.dir={run}")
    assert result.returncode == 1
    lines = (result.stdout + result.stderr).strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("config error: ") and message in lines[0], lines
    assert not run.exists()


def test_a_refused_multirun_member_leaves_no_folder(tmp_path: Path):
    sweep = tmp_path / "sweep"
    result = launch("-m", "seed=0,1", "train.batch_size=0", f"hydra.sweep.dir={sweep}")
    assert result.returncode == 1 and "config error: train.batch_size must be >= 1" in result.stderr
    assert not [p for p in sweep.glob("*") if p.is_dir()]
    result = launch("-m", "seed=0,1", "+train.foo=1", f"hydra.sweep.dir={sweep}")
    assert result.returncode == 1 and "train.foo: unknown key" in result.stderr


def test_a_refused_resume_keeps_the_run_folder(tmp_path: Path):
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    launch("experiment=smoke", "train.env_steps=500", f"hydra.run.dir={run}")  # a refused write
    result = launch(f"resume={run}", "train.batch_size=0")
    assert result.returncode == 1 and result.stderr.startswith("config error: ")
    assert (run / ".hydra" / "config.yaml").is_file()


def test_help_says_what_the_app_does_its_modes_groups_and_keys():
    out = launch("--help").stdout
    assert out.startswith("physdreamer: Dreamer with its world model split in two")
    for mode in ("train", "eval", "pretrain_dynamics", "transfer", "transfer_comparison", "report"):
        assert f"\n  {mode} " in out, mode
    assert "agent: dreamer, dreamer_proprio, physdreamer" in out
    assert "logger: csv, none, tensorboard, wandb" in out
    for key in ("seed=", "train.env_steps=", "resume=", "eval.lake=", "device=", "threads="):
        assert f"\n  {key}" in out, key
