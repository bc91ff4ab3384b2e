"""Evaluation conditions: a trained agent under a perturbation (an option, or one with values
overridden), written into a run folder as ``eval/eval_<condition>.{npz,settings.yaml,json}``
and plots: what ``mode=eval`` does for one condition and ``mode=train`` for each of
``eval.conditions`` after training, and what ``mode=report`` reads."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from torch import nn

from physdreamer.config import (
    SETTINGS_SUFFIX,
    condition,
    condition_name,
    run_folder_config,
    target_config,
    with_groups,
)
from physdreamer.results.plots import reward_boxplot, trajectories
from physdreamer.runs.build import trained_agent
from physdreamer.runs.evaluate import run_evaluation
from physdreamer.runs.run import Run


def run_agent(folder: Path) -> tuple[DictConfig, nn.Module]:
    """A run folder's config (the robot and conditions it acts under) and its trained agent:
    a transfer run's as :func:`physdreamer.runs.transfer.transfer` built it, and for a folder of
    ``mode=eval`` of another run (``run_dir``, e.g. Fig. 5's direct/) that run's."""
    cfg = run_folder_config(folder)
    agent_cfg, checkpoint = cfg, folder / "checkpoint.pt"
    if cfg.mode == "transfer":
        agent_cfg = target_config(cfg, run_folder_config(cfg.transfer.source_run))
    elif cfg.mode == "eval" and Path(cfg.run_dir).resolve() != folder.resolve():
        agent_cfg, checkpoint = run_folder_config(cfg.run_dir), Path(cfg.run_dir) / "checkpoint.pt"
    return cfg, trained_agent(agent_cfg, checkpoint)


#: the eval settings that change what an evaluation measures (beside the perturbation)
PROTOCOL_KEYS = ("lake", "episodes", "warmup", "max_steps")


def evaluation_settings(
    perturbation: DictConfig, eval_cfg: DictConfig, seed: int, baseline: DictConfig | None = None
) -> dict[str, Any]:
    """What an ``eval/eval_<condition>`` evaluation ran with (its ``.settings.yaml``): the
    condition, the perturbation, the eval protocol (less its list of conditions) and the seed.
    The condition names the perturbation (:func:`physdreamer.config.condition_name`) and, on
    another lake than ``baseline``'s (the run's config), the lake: ``nominal@lake=held_out``."""
    protocol = OmegaConf.to_container(eval_cfg, resolve=True)
    protocol.pop("conditions", None)
    name = condition_name(perturbation)
    lake = OmegaConf.select(baseline, "eval.lake") if baseline is not None else None
    if lake is not None and eval_cfg.lake != lake:
        name = f"{name}@lake={eval_cfg.lake}"
    return {
        "condition": name,
        "perturbation": OmegaConf.to_container(perturbation, resolve=True),
        "eval": protocol,
        "seed": int(seed),
    }


def check_not_replacing(run: Run, settings: dict[str, Any]) -> None:
    """Refuse (SystemExit, one line) to write an evaluation over one of the same condition
    measured otherwise (other episodes, warm-up, max steps or seed): name both settings."""
    saved_path = run.evals / f"eval_{settings['condition']}{SETTINGS_SUFFIX}"
    if not saved_path.is_file():
        return
    saved = OmegaConf.to_container(OmegaConf.load(saved_path))
    ours = {**{k: settings["eval"].get(k) for k in PROTOCOL_KEYS}, "seed": settings["seed"]}
    theirs = {**{k: saved.get("eval", {}).get(k) for k in PROTOCOL_KEYS}, "seed": saved.get("seed")}
    differ = [k for k in ours if ours[k] != theirs[k]]
    if differ:
        raise SystemExit(
            f"eval error: {saved_path.parent}/eval_{settings['condition']}.* was measured with "
            f"{', '.join(f'{k}={theirs[k]}' for k in differ)}; this evaluation has "
            f"{', '.join(f'{k}={ours[k]}' for k in differ)}. Evaluate with its settings, or "
            f"remove those files first"
        )


def evaluation_done(run: Run, settings: dict[str, Any]) -> bool:
    """Whether ``run`` holds a finished evaluation with these settings (its JSON summary is
    written last, after the ``.npz`` and the settings)."""
    tag = f"eval_{settings['condition']}"
    saved = run.evals / f"{tag}{SETTINGS_SUFFIX}"
    return (
        (run.evals / f"{tag}.json").is_file()
        and saved.is_file()
        and (OmegaConf.to_container(OmegaConf.load(saved)) == settings)
    )


def evaluate_condition(
    run_cfg: DictConfig,
    agent: nn.Module,
    run: Run,
    perturbation: DictConfig,
    eval_cfg: DictConfig,
    seed: int,
) -> dict[str, float]:
    """``agent`` under ``perturbation`` on ``run_cfg``'s robot with the ``eval_cfg`` protocol:
    ``eval/eval_<condition>.npz`` (per step), its settings (``.settings.yaml``, what
    ``mode=report`` reads the condition and warm-up from), plots, and last the JSON summary;
    ``<condition>`` names the perturbation and a lake other than ``run_cfg``'s
    (:func:`evaluation_settings`); one measured otherwise is not replaced
    (:func:`check_not_replacing`)."""
    import envs

    settings = evaluation_settings(perturbation, eval_cfg, seed, baseline=run_cfg)
    check_not_replacing(run, settings)
    tag = f"eval_{settings['condition']}"
    summary = run.evals / f"{tag}.json"
    summary.unlink(missing_ok=True)  # present only once this evaluation is complete
    cfg = with_groups(run_cfg, perturbation=perturbation, eval=eval_cfg)
    stats = run_evaluation(cfg, agent, run, tag, seed + 10_000)
    OmegaConf.save(OmegaConf.create(settings), run.evals / f"{tag}{SETTINGS_SUFFIX}")
    arrays = dict(np.load(run.evals / f"{tag}.npz"))
    label = f"{run_cfg.agent.name} / {settings['condition']}"
    reward_boxplot({label: arrays}, run.plots / f"{tag}_boxplot.png", warmup=eval_cfg.warmup)
    lake = envs.evaluation_lake()
    trajectories(
        {label: arrays["pose"]}, lake.shore, lake.follow_line, run.plots / f"{tag}_trajectories.png"
    )
    partial = summary.with_name(f".{summary.name}.tmp")
    partial.write_text(json.dumps(stats, indent=2))
    partial.replace(summary)
    print(f"[physdreamer] {run.root}: evaluated under {settings['condition']}")
    print(json.dumps(stats, indent=2))
    return stats


def evaluate_conditions(cfg: DictConfig, run_dir: str | Path) -> dict[str, dict[str, float]]:
    """The trained run in ``run_dir`` under each of ``cfg.eval.conditions``; a condition whose
    evaluation is there with the same settings is skipped. Returns the new summaries."""
    run, agent, done = Run(run_dir), None, {}
    for spec in cfg.eval.conditions:
        perturbation = condition(spec)
        if evaluation_done(run, evaluation_settings(perturbation, cfg.eval, cfg.seed)):
            print(f"[physdreamer] {run.root}: {condition_name(perturbation)} evaluated, skipped")
            continue
        if agent is None:
            agent = trained_agent(cfg, run.checkpoint)
        stats = evaluate_condition(cfg, agent, run, perturbation, cfg.eval, cfg.seed)
        done[condition_name(perturbation)] = stats
    return done
