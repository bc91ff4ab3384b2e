"""``mode=...`` → the function that runs it, each ``(cfg, run_dir)``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from physdreamer.build import build_agent, checkpoint_meta
from physdreamer.checkpoint import load_checkpoint
from physdreamer.config import run_folder_config, with_groups
from physdreamer.plots import reward_boxplot, trajectories
from physdreamer.pretrain import pretrain
from physdreamer.report import SETTINGS_SUFFIX, ReportError, write_report
from physdreamer.train import Run, run_evaluation, train
from physdreamer.transfer import transfer


def evaluate_run(cfg: DictConfig, run_dir: str | Path) -> dict[str, float]:
    """``mode=eval run_dir=...``: the run's agent under this command's ``perturbation`` (and
    ``eval`` settings); writes ``eval/eval_<perturbation>.npz``, a JSON summary, the settings
    used (``eval/eval_<perturbation>.settings.yaml``: perturbation, eval, seed; what
    ``mode=report`` reads the warm-up from) and plots there."""
    import envs

    run = Run(cfg.run_dir)
    run_cfg = run_folder_config(run.root)
    if not run.checkpoint.exists():
        raise FileNotFoundError(f"{run.root} has no checkpoint.pt: nothing to evaluate")
    run_cfg = with_groups(run_cfg, perturbation=cfg.perturbation, eval=cfg.eval)
    agent = build_agent(run_cfg)
    load_checkpoint(
        run.checkpoint,
        modules={"agent": agent},
        expected_meta=checkpoint_meta(run_cfg),
        restore_rng=False,
    )
    tag = f"eval_{cfg.perturbation.name}"
    stats = run_evaluation(run_cfg, agent, run, tag, cfg.seed + 10_000)
    (run.evals / f"{tag}.json").write_text(json.dumps(stats, indent=2))
    settings = {"perturbation": cfg.perturbation, "eval": cfg.eval, "seed": cfg.seed}
    OmegaConf.save(OmegaConf.create(settings), run.evals / f"{tag}{SETTINGS_SUFFIX}")
    arrays = dict(np.load(run.evals / f"{tag}.npz"))
    label = f"{run_cfg.agent.name} / {cfg.perturbation.name}"
    reward_boxplot({label: arrays}, run.plots / f"{tag}_boxplot.png", warmup=cfg.eval.warmup)
    lake = envs.evaluation_lake()
    trajectories(
        {label: arrays["pose"]}, lake.shore, lake.follow_line, run.plots / f"{tag}_trajectories.png"
    )
    print(json.dumps(stats, indent=2))
    return stats


def report(cfg: DictConfig, run_dir: str | Path) -> Path:
    """``mode=report report.dir=<folder>``: results.csv, results.md and the figures of every run
    folder under it (:func:`physdreamer.report.write_report`); a folder without run folders
    exits with ``report error: ...``."""
    try:
        return write_report(cfg.report)
    except ReportError as error:
        raise SystemExit(f"report error: {error}") from None


MODES = {
    "train": train,
    "eval": evaluate_run,
    "pretrain_dynamics": pretrain,
    "transfer": transfer,
    "report": report,
}
