"""Reliability of runs (issue 9): a typo'd ``resume=``, a replay left without its checkpoint, a
checkpoint temp file left by a killed save, non-finite or out-of-range settings, and a run
killed during its first evaluation. Training runs use the ``smoke`` preset at 500 env steps."""

from __future__ import annotations

import csv
import math
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
import torch
from conftest import compose_cfg, launch, ok, start_launch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torch import nn

from envs.shore_following import ShoreFollowingEnv
from physdreamer import config as schema
from physdreamer.results.curves import learning_curves
from physdreamer.results.folders import FIELDS, read_metrics
from physdreamer.runs.checkpoint import (
    load_checkpoint,
    previous_path,
    read_checkpoint,
    save_checkpoint,
)
from physdreamer.runs.metrics import MetricsLogger
from physdreamer.runs.replay import make_replay, reopen_replay, save_replay
from physdreamer.runs.runtime import GracefulStop
from physdreamer.runs.train import train

#: the smoke preset, one episode of training, one short evaluation, one thread
FAST = (
    "experiment=smoke",
    "train.env_steps=500",
    "eval.max_steps=30",
    "eval.warmup=5",
    "threads=1",
    "logger=csv",
)


def orphan_replay(run: Path) -> Path:
    """A run folder whose replay holds data but whose checkpoint is gone; the data file."""
    data = run / "replay" / "storage" / "old_run.memmap"
    data.parent.mkdir(parents=True)
    data.write_bytes(b"\0" * 64)
    return data


def test_resume_of_a_missing_folder_fails_naming_it(tmp_path: Path):
    missing = tmp_path / "no_such_run"
    result = launch(*FAST, "train.plots=false", f"resume={missing}")
    assert result.returncode != 0
    assert f"config error: resume={missing}: no such run folder" in result.stderr
    assert not missing.exists(), "a fresh run was started at the typo'd path"
    tmp_path.joinpath("not_a_run").mkdir()
    node = OmegaConf.create({"dir": f"${{resume_or:'{tmp_path / 'not_a_run'}',fresh}}"})
    with pytest.raises(SystemExit, match="not a physdreamer run folder"):
        _ = node.dir


def test_replay_whose_checkpoint_is_gone_is_refused_and_kept(tmp_path: Path):
    data = orphan_replay(tmp_path)
    (tmp_path / "checkpoint.pt.prev").write_bytes(b"a checkpoint was completed here")
    with pytest.raises(FileNotFoundError, match="no checkpoint.pt.*resume_fresh=true"):
        train(compose_cfg(*FAST, "train.plots=false"), tmp_path)
    assert data.is_file(), "the replay was deleted"
    assert not (tmp_path / "checkpoint.pt").exists()


def test_replay_of_a_run_killed_before_its_first_checkpoint_starts_again(tmp_path: Path):
    data = orphan_replay(tmp_path)
    (tmp_path / ".checkpoint.pt.k1ll3d.tmp").write_bytes(b"half a checkpoint")
    train(compose_cfg(*FAST, "train.plots=false"), tmp_path)
    assert not data.exists()
    assert read_checkpoint(tmp_path / "checkpoint.pt")["counters"]["env_steps"] == 500


def test_resume_fresh_discards_the_replay_and_metrics_and_trains(tmp_path: Path):
    data = orphan_replay(tmp_path)
    (tmp_path / "metrics.csv").write_text("step,updates,name,value\n9000,90,eval/stale,1\n")
    train(compose_cfg(*FAST, "train.plots=false", "resume_fresh=true"), tmp_path)
    assert not data.exists()
    counters = read_checkpoint(tmp_path / "checkpoint.pt")["counters"]
    assert counters["env_steps"] == 500
    names = {row["name"] for row in read_metrics(tmp_path / "metrics.csv")}
    assert "eval/stale" not in names and "eval/reward_distance_mean" in names


def test_next_save_removes_a_killed_saves_temp_file(tmp_path: Path):
    path = tmp_path / "checkpoint.pt"
    leftover = tmp_path / ".checkpoint.pt.k1ll3d.tmp"
    leftover.write_bytes(b"half a checkpoint")
    other = tmp_path / ".dynamics.pt.k1ll3d.tmp"  # another file's temp: not ours to remove
    other.write_bytes(b"")
    module = nn.Linear(2, 2)
    save_checkpoint(path, modules={"m": module}, optimizers=None, counters={}, meta={})
    assert not leftover.exists()
    assert other.exists()
    load_checkpoint(path, modules={"m": module}, restore_rng=False)


@pytest.mark.parametrize(
    "override, key",
    [
        ("seed=-1", "seed"),
        ("threads=0", "threads"),
        ("train.env_steps=0", "train.env_steps"),
        ("train.batch_size=0", "train.batch_size"),
        ("train.seq_len=0", "train.seq_len"),
        ("train.updates_per_episode=-1", "train.updates_per_episode"),
        ("train.eval_every_episodes=0", "train.eval_every_episodes"),
        ("train.checkpoint_every_updates=0", "train.checkpoint_every_updates"),
        ("eval.episodes=0", "eval.episodes"),
        ("learner.model_lr=0", "learner.model_lr"),
        ("learner.actor_lr=-1e-4", "learner.actor_lr"),
        ("learner.value_lr=nan", "learner.value_lr"),
        ("learner.grad_clip=0", "learner.grad_clip"),
        ("agent.model.gamma=nan", "agent.model.gamma"),
        ("perturbation.damping_scale=inf", "perturbation.damping_scale"),
        ("dynamics.lr=-inf", "dynamics.lr"),
        ("train.prefill_hold=0", "train.prefill_hold"),
        ("train.disk_reserve_mb=-1", "train.disk_reserve_mb"),
        ("train.prefill_policy=expert", "train.prefill_policy"),
    ],
)
def test_validate_rejects_out_of_range_and_non_finite_values(override: str, key: str):
    cfg = compose_cfg("experiment=smoke", override)
    with pytest.raises(ValueError, match=f"^{key} must be"):
        schema.validate(cfg)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        *[
            ({name: value}, f"{name} must be finite")
            for name in (
                "damping_scale",
                "current_speed",
                "proprio_noise",
                "laser_noise",
                "laser_dropout",
            )
            for value in (math.nan, math.inf)
        ],
        (dict(spawn_lateral=math.inf), "spawn_lateral must be finite"),
        (dict(damping_scale=51.0), r"damping_scale must be in \(0, 50\].*diverges"),
        (dict(damping_scale=200.0), r"damping_scale must be in \(0, 50\]"),
    ],
)
def test_simulator_rejects_non_finite_and_unstable_arguments(kwargs: dict, message: str):
    with pytest.raises(ValueError, match=message):
        ShoreFollowingEnv(n_beams=16, lake="evaluation", **kwargs)


def test_a_repeated_sigterm_keeps_stopping_gracefully_and_sigint_interrupts():
    """``timeout make run`` delivers SIGTERM twice (to make's group and through make): the
    second must not cut the checkpoint short; a second Ctrl-C still does."""
    with GracefulStop() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.requested and stop.signum == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)


def test_metrics_header_is_on_disk_at_creation(tmp_path: Path):
    logger = MetricsLogger(tmp_path, OmegaConf.create({"logger": {"backend": "csv"}}))
    with open(tmp_path / "metrics.csv", newline="") as f:
        assert tuple(next(csv.reader(f))) == FIELDS
    logger.close()


def test_learning_curves_read_files_without_header_or_rows(tmp_path: Path):
    headerless = tmp_path / "headerless.csv"
    headerless.write_text("0,0,eval/reward_distance_mean,2.5\n0,0,eval/reward_velocity_mean,0\n")
    assert [row["step"] for row in read_metrics(headerless)] == [0, 0]
    header_only = tmp_path / "header_only.csv"
    header_only.write_text(",".join(FIELDS) + "\n")
    for metrics in (headerless, header_only):
        assert learning_curves(metrics, tmp_path / f"{metrics.stem}.png").is_file()


def test_resume_after_a_kill_during_the_first_evaluation(tmp_path: Path):
    """What a SIGKILL during the first evaluation left: an empty metrics.csv (its header was
    still buffered), an empty replay folder, no checkpoint."""
    (tmp_path / "metrics.csv").write_text("")
    (tmp_path / "replay").mkdir()
    train(compose_cfg(*FAST), tmp_path)
    rows = read_metrics(tmp_path / "metrics.csv")
    assert (tmp_path / "metrics.csv").read_text().startswith(",".join(FIELDS))
    assert "eval/reward_distance_mean" in {row["name"] for row in rows}
    assert (tmp_path / "plots" / "learning_curves.png").is_file()


def test_a_damaged_checkpoint_is_refused_naming_the_previous_one(tmp_path: Path):
    path, module = tmp_path / "checkpoint.pt", nn.Linear(4, 4)
    save = dict(modules={"m": module}, optimizers=None, meta={})
    save_checkpoint(path, counters={"updates": 1}, **save)
    assert not previous_path(path).exists()
    save_checkpoint(path, counters={"updates": 2}, **save)
    assert read_checkpoint(previous_path(path))["counters"] == {"updates": 1}
    assert read_checkpoint(path)["counters"] == {"updates": 2}
    legacy = tmp_path / "legacy.pt"  # written before checkpoints carried a checksum
    torch.save(read_checkpoint(path), legacy)
    assert load_checkpoint(legacy, modules={"m": module})["counters"] == {"updates": 2}
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 16] = bytes(16)  # 16 bytes zeroed inside the payload
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"corrupted .*checkpoint.pt.prev: move it"):
        load_checkpoint(path, modules={"m": module}, restore_rng=False)
    path.write_bytes(bytes(data[: middle]))  # truncated
    with pytest.raises(ValueError, match="checkpoint.pt is truncated"):
        load_checkpoint(path, modules={"m": module}, restore_rng=False)
    previous_path(path).unlink()
    with pytest.raises(ValueError, match="no previous checkpoint is kept.*resume_fresh=true"):
        load_checkpoint(path, modules={"m": module}, restore_rng=False)


def test_a_truncated_replay_file_is_refused_not_refilled_with_zeros(tmp_path: Path):
    replay = make_replay(tmp_path / "replay", capacity=64, slice_len=4, batch_size=2)
    replay.extend(TensorDict(laser=torch.rand(20, 8), batch_size=[20]))
    save_replay(replay)
    reopen_replay(tmp_path / "replay", 64, 4, 2)  # intact: opens
    laser = tmp_path / "replay" / "storage" / "laser.memmap"
    size = laser.stat().st_size
    with open(laser, "r+b") as file:
        file.truncate(size // 2)
    with pytest.raises(ValueError, match=rf"laser.memmap is {size // 2} bytes.*says {size}"):
        reopen_replay(tmp_path / "replay", 64, 4, 2)
    assert laser.stat().st_size == size // 2, "the refused replay was modified"


#: three episodes (the first one random prefill), 40 updates after each, a checkpoint every
#: 2 updates: a kill lands inside an update block
BLOCKS = (*FAST, "train.env_steps=1500", "train.updates_per_episode=40",
          "train.checkpoint_every_updates=2", "train.plots=false")


def start_run(run: Path, args: tuple[str, ...] = BLOCKS) -> subprocess.Popen:
    """``launch.py args`` into ``run``, in the background; its stderr is piped."""
    return start_launch(*args, f"hydra.run.dir={run}", stderr=subprocess.PIPE)


def wait_for_checkpoint(run: Path, proc: subprocess.Popen, ready) -> dict:
    """Poll ``run``'s checkpoint until ``ready(payload)``; the payload."""
    deadline = time.monotonic() + 200
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            payload = read_checkpoint(run / "checkpoint.pt")
        except (FileNotFoundError, ValueError):  # not written yet
            time.sleep(0.05)
            continue
        if ready(payload):
            return payload
        time.sleep(0.05)
    raise AssertionError(f"the run ended or stalled first: {proc.poll()}")


def metric_rows(run: Path) -> list[tuple[str, str, str, str]]:
    """``run``'s metrics.csv rows (step, updates, name, value), its wall-time rows left out."""
    return [(r["step"], r["updates"], r["name"], r["value"])
            for r in read_metrics(run / "metrics.csv") if not r["name"].startswith("time/")]


def resume_and_check_complete(run: Path) -> None:
    """Resume ``run``: it ends with every update done and every evaluation logged, once."""
    ok(launch(*BLOCKS, f"resume={run}"))
    payload = read_checkpoint(run / "checkpoint.pt")
    assert payload["optimizers"]["learner"]["num_updates"] == 120
    assert payload["counters"]["updates_owed"] == 0 and payload["counters"]["eval_owed"] == 0
    evals = [(r["step"], r["updates"]) for r in read_metrics(run / "metrics.csv")
             if r["name"] == "eval/reward_distance_mean"]
    assert evals == [(0, 0), (500, 40), (1000, 80), (1500, 120)]


def test_a_kill_inside_an_update_block_is_resumed_with_every_update(tmp_path: Path):
    run = tmp_path / "run"
    proc = start_run(run)
    killed = wait_for_checkpoint(run, proc, lambda p: 0 < p["counters"]["updates_owed"] < 40)
    proc.kill()
    proc.wait()
    assert killed["counters"]["env_steps"] >= 500
    resume_and_check_complete(run)


def test_sigterm_exits_143_and_the_resume_finishes_the_run(tmp_path: Path):
    run = tmp_path / "run"
    proc = start_run(run)
    wait_for_checkpoint(run, proc, lambda p: p["counters"]["updates_owed"] > 0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err[-2000:]
    assert "stopped by SIGTERM at" in err and f"resume={run}" in err
    stopped = read_checkpoint(run / "checkpoint.pt")["counters"]
    assert stopped["updates_owed"] > 0 or stopped["eval_owed"]
    resume_and_check_complete(run)


def test_a_sigterm_before_the_first_steps_are_stored_stops_cleanly_and_resume_trains(
    tmp_path: Path,
):
    """A SIGTERM while the first collector is built (metrics.csv is written just before the
    handler is installed; building the collector and the first 500 steps take longer than
    0.02 s): exit 143 with the resume
    line, no checkpoint of an empty replay, and ``resume=`` trains the run from the start."""
    run = tmp_path / "run"
    proc = start_run(run, FAST)
    deadline = time.monotonic() + 120
    while not (run / "metrics.csv").exists() and time.monotonic() < deadline:
        time.sleep(0.005)
    time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143 and "Traceback" not in err, err[-2000:]
    assert "stopped by SIGTERM at 0 env steps" in err and f"resume={run}" in err
    assert not (run / "checkpoint.pt").exists()
    ok(launch(*FAST, f"resume={run}"))
    assert read_checkpoint(run / "checkpoint.pt")["counters"]["env_steps"] == 500


def test_a_disk_without_room_for_an_episode_stops_the_run_before_it_writes(tmp_path: Path):
    cfg = compose_cfg(*FAST, "train.env_steps=1000", "train.plots=false")
    train(cfg, tmp_path)  # a finished run of two episodes
    before = read_checkpoint(tmp_path / "checkpoint.pt")["counters"]
    free_mb = shutil.disk_usage(tmp_path).free // 2**20
    more = compose_cfg(*FAST, "train.env_steps=1500", "train.plots=false",
                       f"train.disk_reserve_mb={free_mb + 10_000}")
    with pytest.raises(OSError, match="MB free on the disk of .*checkpoint is intact.*resume="):
        train(more, tmp_path)
    assert read_checkpoint(tmp_path / "checkpoint.pt")["counters"] == before
    train(compose_cfg(*FAST, "train.env_steps=1500", "train.plots=false"), tmp_path)
    assert read_checkpoint(tmp_path / "checkpoint.pt")["counters"]["env_steps"] == 1500


def test_a_replay_saved_after_its_checkpoint_resumes_at_the_checkpoint(tmp_path: Path):
    """A kill between the replay's save and the checkpoint's leaves the replay one batch
    ahead; the resume reopens the save the checkpoint saw, so no steps are stored twice."""
    cfg = compose_cfg(*FAST, "train.env_steps=500", "train.plots=false")
    t = cfg.train
    train(cfg, tmp_path)
    replay = reopen_replay(tmp_path / "replay", t.replay_capacity, t.seq_len, t.batch_size)
    replay.extend(replay.storage[:500].clone())  # the batch whose checkpoint the kill prevented
    save_replay(replay)
    del replay
    train(compose_cfg(*FAST, "train.env_steps=1000", "train.plots=false"), tmp_path)
    replay = reopen_replay(tmp_path / "replay", t.replay_capacity, t.seq_len, t.batch_size)
    assert replay.write_count == 1000, "the orphaned batch was kept"
    assert read_checkpoint(tmp_path / "checkpoint.pt")["counters"]["replay_writes"] == 1000


def test_a_resumed_run_is_the_uninterrupted_run(tmp_path: Path):
    """Same metrics, to the last digit, with a SIGTERM and a resume in the middle (one thread;
    each episode's env is seeded from ``seed + episodes``, the RNG states are checkpointed)."""
    whole = tmp_path / "whole"
    ok(launch(*BLOCKS, f"hydra.run.dir={whole}"))
    run = tmp_path / "stopped"
    proc = start_run(run)
    wait_for_checkpoint(run, proc, lambda p: 0 < p["counters"]["updates_owed"] < 40)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=120)
    assert proc.returncode == 143
    resume_and_check_complete(run)

    assert metric_rows(run) == metric_rows(whole)


def test_a_stopped_transfer_resumes_to_the_uninterrupted_transfer(tmp_path: Path):
    """An offline transfer stopped by SIGTERM mid-updates continues from its checkpoint with
    ``resume=``: the same metrics, to the last digit, as one that was never stopped."""
    source = tmp_path / "source"
    ok(launch(*FAST, "train.plots=false", f"hydra.run.dir={source}"))
    args = (*FAST, "mode=transfer", "transfer=heron_to_husky", "robot=husky",
            "dynamics=analytic", "transfer.updates=60", "train.checkpoint_every_updates=2",
            f"transfer.source_run={source}")
    whole = tmp_path / "whole"
    ok(launch(*args, f"hydra.run.dir={whole}"))
    run = tmp_path / "stopped"
    proc = start_run(run, args)
    wait_for_checkpoint(run, proc, lambda p: 0 < p["counters"]["updates"] < 60)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143 and f"resume={run}" in err
    assert "resumed the transfer" in ok(launch(f"resume={run}")).stdout
    assert read_checkpoint(run / "checkpoint.pt")["counters"]["updates"] == 60
    assert (run / "eval" / "transfer.npz").is_file()
    assert metric_rows(run) == metric_rows(whole)


def test_a_resume_with_other_settings_is_refused_and_leaves_the_run_untouched(tmp_path: Path):
    run = tmp_path / "run"
    args = (*FAST, "train.plots=false")
    ok(launch(*args, f"hydra.run.dir={run}"))
    files = {f.name: f.read_bytes() for f in (run / ".hydra").glob("*.yaml")}
    for overrides, named in ((["robot=husky"], "robot.name='husky' (run: 'heron')"),
                             (["perturbation=current"], "perturbation.name='current'"),
                             (["agent.model.horizon=4"], "agent.model.horizon=4 (run: 5)")):
        refused = launch(*args, *overrides, f"resume={run}")
        assert refused.returncode != 0
        assert "with settings that differ from the run's" in refused.stderr, refused.stderr
        assert named in refused.stderr
        assert {f.name: f.read_bytes() for f in (run / ".hydra").glob("*.yaml")} == files
    ok(launch(*args, "train.env_steps=1000", f"resume={run}"))  # going on longer: a resume
    assert read_checkpoint(run / "checkpoint.pt")["counters"]["env_steps"] == 1000


def test_resume_alone_continues_the_run_with_its_own_settings(tmp_path: Path):
    """The run's preset, group option and overrides come back without being repeated; a
    resumable change (a longer run) lands in its config for the next resume."""
    run = tmp_path / "run"
    ok(launch(*FAST, "train.plots=false", "dynamics=analytic", "agent.model.gamma=0.9",
              f"hydra.run.dir={run}"))
    overrides = (run / ".hydra" / "overrides.yaml").read_bytes()
    ok(launch(f"resume={run}"))  # finished: the run's 500 steps, not the default's 60,000
    assert read_checkpoint(run / "checkpoint.pt")["counters"]["env_steps"] == 500
    assert OmegaConf.load(run / ".hydra" / "config.yaml").train.env_steps == 500
    ok(launch("threads=1", "train.env_steps=1000", f"resume={run}"))
    assert read_checkpoint(run / "checkpoint.pt")["counters"]["env_steps"] == 1000
    config = OmegaConf.load(run / ".hydra" / "config.yaml")
    assert config.agent.model.gamma == 0.9 and config.agent.model.horizon == 5  # smoke's
    assert config.dynamics.name == "analytic" and config.train.env_steps == 1000
    assert (run / ".hydra" / "overrides.yaml").read_bytes() == overrides


def replay_rows(run: Path):
    data = reopen_replay(run / "replay", 1_000_000, 10, 4)
    return data[: len(data)].exclude("index")


@pytest.mark.slow
def test_ten_random_sigkills_leave_the_run_as_if_it_had_never_stopped(tmp_path: Path):
    """SIGKILL at 10 random moments (collection, updates, evaluations, checkpoint writes), a
    resume after each; the finished run equals an uninterrupted one: counters, every metric
    row (no duplicate, none missing) and every replay row."""
    import random

    rng = random.Random(0)
    whole = tmp_path / "whole"
    ok(launch(*BLOCKS, f"hydra.run.dir={whole}"))
    run = tmp_path / "killed"
    command = (*BLOCKS, f"hydra.run.dir={run}")
    kills = 0
    while kills < 10:
        proc = start_launch(*command)
        time.sleep(rng.uniform(2.0, 12.0))
        if proc.poll() is not None:  # finished before the kill: nothing left to interrupt
            break
        proc.kill()
        proc.wait()
        kills += 1
        if (run / ".hydra").is_dir():
            command = (*BLOCKS, "resume_fresh=true", f"resume={run}")
    assert kills >= 5, "the run finished too early for the test to mean anything"
    resume_and_check_complete(run)

    assert metric_rows(run) == metric_rows(whole)
    killed, reference = replay_rows(run), replay_rows(whole)
    assert killed.shape == reference.shape == torch.Size([1500])
    for key in reference.keys(True, True):
        if key not in (("next", "truncated"), ("next", "done"), "truncated", "done"):
            assert torch.equal(killed[key], reference[key]), key


@pytest.mark.slow
def test_a_full_disk_stops_the_run_cleanly_and_it_resumes_once_there_is_room(tmp_path: Path):
    """A real small disk (a 6 MB tmpfs; needs root): the run stops with a message, not a
    SIGBUS, its checkpoint loads, and once the disk is grown it finishes."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=6m", "tmpfs", str(disk)],
                             capture_output=True)
    if mounted.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        run = disk / "run"
        args = [*FAST, "train.env_steps=6000", "train.plots=false", "train.disk_reserve_mb=3"]
        full = launch(*args, f"hydra.run.dir={run}")
        assert full.returncode == 1, (full.returncode, full.stderr[-2000:])  # not -7 (SIGBUS)
        assert "disk full: only" in full.stderr and "checkpoint is intact" in full.stderr
        stopped = read_checkpoint(run / "checkpoint.pt")["counters"]
        assert 0 < stopped["env_steps"] < 6000
        subprocess.run(["mount", "-o", "remount,size=64m", str(disk)], check=True)
        ok(launch(*args, f"resume={run}"))
        assert read_checkpoint(run / "checkpoint.pt")["counters"]["env_steps"] == 6000
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)
