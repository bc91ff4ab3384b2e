"""A sweep member on a scheduler, through submitit (``hydra/launcher=submitit_local``, the same
requeue path as ``slurm``): preempted mid-run by submitit's requeue signal (what SLURM sends
before a time limit or a preemption), it checkpoints, submitit requeues it, and it resumes in
the same folder until it finishes, as if it had never stopped."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from conftest import launch, ok, start_launch
from test_reliability import BLOCKS, metric_rows, resume_and_check_complete

from physdreamer.runs.checkpoint import read_checkpoint


def member_processes(marker: str) -> list[int]:
    """The pids of the submitit job processes (``submitit.core._submit``) whose command line
    names ``marker``."""
    pids = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            args = cmdline.read_bytes().split(b"\0")
        except OSError:  # the process ended meanwhile
            continue
        if b"submitit.core._submit" in args and any(marker.encode() in a for a in args):
            pids.append(int(cmdline.parent.name))
    return pids


@pytest.mark.slow
def test_a_preempted_submitit_member_is_requeued_and_finishes_as_if_never_stopped(
    tmp_path: Path,
):
    whole = tmp_path / "whole"
    ok(launch(*BLOCKS, f"hydra.run.dir={whole}"))
    # the sweep folder is named at launch (${now:}); the requeued member must find the same one
    sweep = tmp_path / "sweeps"
    proc = start_launch("-m", "hydra/launcher=submitit_local", *BLOCKS, "seed=0",
                        f"hydra.sweep.dir={sweep}/" + "${now:%H-%M-%S-%f}")
    deadline = time.monotonic() + 300
    member = None
    while time.monotonic() < deadline and proc.poll() is None:
        folders = list(sweep.glob("*/0_physdreamer_heron_nominal_s0"))
        try:
            payload = read_checkpoint(folders[0] / "checkpoint.pt") if folders else None
        except (FileNotFoundError, ValueError):  # not written yet
            payload = None
        if payload and 0 < payload["optimizers"]["learner"]["num_updates"] < 80:
            member = folders[0]
            break
        time.sleep(0.05)
    assert member is not None, f"the member never reached mid-run: {proc.poll()}"
    pids = member_processes(str(sweep))
    assert len(pids) == 1, pids
    os.kill(pids[0], signal.SIGUSR2)  # submitit's requeue signal (its default)
    assert proc.wait(timeout=400) == 0
    log = "".join(p.read_text() for p in sweep.rglob("*_log.*"))
    assert "SIGUSR2: checkpointing, then exiting" in log
    assert "Requeued job" in log
    assert list(sweep.glob("*/*_s0")) == [member]  # one folder: the requeued member's own
    resume_and_check_complete(member)  # finished: nothing left to do, every update once
    assert metric_rows(member) == metric_rows(whole)
