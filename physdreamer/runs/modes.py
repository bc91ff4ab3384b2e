"""``mode=...`` → the function that runs it, each ``(cfg, run_dir)``."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from physdreamer.results.report import ReportError, write_report
from physdreamer.runs.comparison import transfer_comparison
from physdreamer.runs.conditions import evaluate_condition, evaluate_conditions, run_agent
from physdreamer.runs.prediction import predict_runs
from physdreamer.runs.pretrain import pretrain, with_pretrained_dynamics
from physdreamer.runs.run import Run
from physdreamer.runs.train import train, training_finished
from physdreamer.runs.transfer import transfer


def evaluate_run(cfg: DictConfig, run_dir: str | Path) -> dict[str, float]:
    """``mode=eval run_dir=...``: the run's agent under this command's ``perturbation`` (any
    option, any value overridden) and ``eval`` settings, written into the run folder by
    :func:`evaluate_condition`, seeded as the run unless ``seed=`` is given; an evaluation
    with the same settings already there is done again, one on another lake is kept beside it
    (``eval_<condition>@lake=<lake>``), and one measured otherwise is refused. A transfer run
    is evaluated with the agent it trained (:func:`physdreamer.runs.conditions.run_agent`)."""
    run = Run(cfg.run_dir)
    run_cfg, agent = run_agent(run.root)
    seed = cfg.seed if _on_command_line("seed") else run_cfg.seed
    return evaluate_condition(run_cfg, agent, run, cfg.perturbation, cfg.eval, seed)


def _on_command_line(key: str) -> bool:
    """Whether this launch's command line sets ``key``."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return True
    return any(o.split("=", 1)[0].lstrip("+~") == key for o in HydraConfig.get().overrides.task)


def train_and_evaluate(cfg: DictConfig, run_dir: str | Path) -> dict[str, float]:
    """``mode=train``: :func:`physdreamer.runs.train.train` in ``run_dir`` (continuing its
    checkpoint; a finished training is recognised from the checkpoint and skipped), then the
    trained agent under each of ``eval.conditions`` (:func:`evaluate_conditions`). Returns the
    last training evaluation (empty when skipped). A frozen slot with
    ``dynamics.checkpoint=pretrain`` is pretrained first (:func:`with_pretrained_dynamics`)."""
    cfg = with_pretrained_dynamics(cfg, run_dir)
    if training_finished(cfg, run_dir):
        print(f"[physdreamer] {run_dir}: training finished ({cfg.train.env_steps} env steps)")
        last = {}
    else:
        last = train(cfg, run_dir)
    evaluate_conditions(cfg, run_dir)
    return last


def full_report(report: DictConfig) -> Path:
    """The report of ``report.dir``: with ``report.prediction`` the runs' Fig. 2 prediction
    errors first (:func:`physdreamer.runs.prediction.predict_runs` simulates, and writes them
    into each run folder), then the tables and figures that read the run folders
    (:func:`physdreamer.results.report.write_report`)."""
    if report.get("prediction", True):
        predict_runs(report)
    return write_report(report)


def report(cfg: DictConfig, run_dir: str | Path) -> Path:
    """``mode=report report.dir=<folder>``: results.csv, results.md and the figures of every run
    folder under it (:func:`full_report`); a folder without run folders exits with
    ``report error: ...``."""
    try:
        return full_report(cfg.report)
    except ReportError as error:
        raise SystemExit(f"report error: {error}") from None


MODES = {
    "train": train_and_evaluate,
    "eval": evaluate_run,
    "pretrain_dynamics": pretrain,
    "transfer": transfer,
    "report": report,
    "transfer_comparison": transfer_comparison,
}
