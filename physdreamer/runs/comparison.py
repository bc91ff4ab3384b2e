"""``mode=transfer_comparison`` (paper Fig. 5, docs/design.md §6): the whole transfer experiment of
one seed as steps, each in a run folder of its own under this job's folder, each skipped when it is
done, so rerunning the command continues it::

    source/            a PhysDreamer run on the source robot (transfer.source_robot), online
    online/            the same agent trained online on the target robot (``robot``)
    transfer_<slot>/   offline transfer, source -> target, with the ``dynamics`` slot (analytic)
    dynamics/          the target robot's dynamics pretrained (frozen_dynamics=pretrain)
    transfer_frozen/   offline transfer with that frozen dynamics model
    direct/            the source run's agent applied unchanged to the target robot

and, last, each compared agent's episode through the evaluation lake's hairpin (Fig. 5c,
``eval/hairpin.npz`` in its folder).

The offline transfers make as many updates as the online run did (the paper's comparison), so
``transfer.updates`` is not used here. A training or transfer step continues its checkpoint; a
killed pretraining starts again. ``mode=report`` over the folder (or over the
multirun of several seeds) draws ``fig5_transfer.png`` and the table; the preset
``experiment=fig5_transfer`` runs it at the end.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from physdreamer.config import (
    SETTINGS_SUFFIX,
    TransferConf,
    group_option,
    run_folder_config,
    save_config,
    with_groups,
)
from physdreamer.runs.build import trained_agent
from physdreamer.runs.checkpoint import read_checkpoint
from physdreamer.runs.conditions import (
    evaluate_condition,
    evaluation_done,
    evaluation_settings,
    run_agent,
)
from physdreamer.runs.evaluate import run_evaluation
from physdreamer.runs.pretrain import pretrain_once
from physdreamer.runs.run import Run
from physdreamer.runs.train import train, training_finished
from physdreamer.runs.transfer import transfer

NO_TRANSFER = OmegaConf.structured(TransferConf(name="none", source_run=None))


def _say(message: str) -> None:
    print(f"[physdreamer] transfer_comparison: {message}", flush=True)


def robot_like(cfg: DictConfig, name: str) -> DictConfig:
    """Robot option ``name`` with ``cfg.robot``'s laser (the robots share the sensor)."""
    robot = group_option("robot", name)
    robot.n_beams = cfg.robot.n_beams
    return robot


def train_step(cfg: DictConfig, folder: Path) -> Path:
    """An online training run in ``folder``: skipped when finished, else trained (continuing
    its checkpoint)."""
    save_config(cfg, folder)
    if training_finished(cfg, folder):
        _say(f"{folder}: training finished, skipped")
    else:
        _say(f"{folder}: training {cfg.agent.name} on the {cfg.robot.name}")
        train(cfg, folder)
    return folder


def learner_updates(run_dir: Path) -> int:
    """The world-model updates a training run made (its checkpoint's learner)."""
    return int(read_checkpoint(Run(run_dir).checkpoint)["optimizers"]["learner"]["num_updates"])


def transfer_step(cfg: DictConfig, folder: Path) -> Path:
    """An offline transfer in ``folder``: skipped when its evaluation is there after
    ``cfg.transfer.updates`` updates, else done (a stopped one continuing its checkpoint)."""
    run = Run(folder)
    if (run.evals / "transfer.npz").is_file() and run.checkpoint.is_file():
        if read_checkpoint(run.checkpoint)["counters"]["updates"] == cfg.transfer.updates:
            _say(f"{folder}: transfer done, skipped")
            return folder
    save_config(cfg, folder)
    _say(
        f"{folder}: offline transfer, dynamics={cfg.dynamics.name}, {cfg.transfer.updates} updates"
    )
    transfer(cfg, folder)
    return folder


def direct_step(cfg: DictConfig, source: Path, folder: Path) -> Path:
    """The source run's agent, as trained (its own dynamics slot too), acting on ``cfg.robot``
    under ``cfg.perturbation``: a run folder whose config is the source run's with the target
    robot and ``mode=eval``, holding ``eval/eval_<condition>.*``."""
    source_cfg = run_folder_config(source)
    # the slot stays the source robot's: resolve it before the robot changes under it
    slot = OmegaConf.create(OmegaConf.to_container(source_cfg.dynamics, resolve=True))
    on_target = with_groups(source_cfg, dynamics=slot, robot=cfg.robot)
    on_target.mode, on_target.run_dir = "eval", str(source)
    save_config(on_target, folder)
    run = Run(folder)
    if evaluation_done(run, evaluation_settings(cfg.perturbation, cfg.eval, cfg.seed)):
        _say(f"{folder}: evaluated, skipped")
        return folder
    _say(f"{folder}: the {source_cfg.robot.name} agent of {source} on the {cfg.robot.name}")
    agent = trained_agent(source_cfg, source / "checkpoint.pt")
    evaluate_condition(on_target, agent, run, cfg.perturbation, cfg.eval, cfg.seed)
    return folder


def hairpin_step(cfg: DictConfig, folder: Path) -> None:
    """Fig. 5c's path of ``folder``'s agent: one episode on the evaluation lake, spawned
    ``transfer_comparison.hairpin_lead`` m of follow line before its sharpest turn, as
    ``eval/hairpin.npz`` (its lead in ``hairpin.settings.yaml``, written last); skipped when
    there with the same lead."""
    run = Run(folder)
    lead = float(cfg.transfer_comparison.hairpin_lead)
    settings = run.evals / f"hairpin{SETTINGS_SUFFIX}"
    if settings.is_file() and OmegaConf.load(settings).get("lead") == lead:
        _say(f"{folder}: hairpin episode there, skipped")
        return
    settings.unlink(missing_ok=True)
    run_cfg, agent = run_agent(folder)
    once = OmegaConf.merge(run_cfg.eval, {"episodes": 1, "lake": "evaluation"})
    run_evaluation(
        with_groups(run_cfg, eval=once), agent, run, "hairpin", cfg.seed, spawn_before_turn=lead
    )
    OmegaConf.save(OmegaConf.create({"lead": lead}), settings)
    _say(f"{folder}: hairpin episode, spawned {lead} m before the turn")


def transfer_comparison(cfg: DictConfig, run_dir: str | Path) -> Path:
    """Every step of the comparison in ``run_dir`` (module docstring); returns the folder."""
    root = Path(run_dir)
    trained = with_groups(cfg, mode="train", transfer=NO_TRANSFER)
    source_robot = robot_like(cfg, cfg.transfer.source_robot)
    source = Path(
        cfg.transfer.source_run
        or train_step(with_groups(trained, robot=source_robot), root / "source")
    )
    online = Path(cfg.transfer.online_run or train_step(trained, root / "online"))
    updates = learner_updates(online)
    pairing = OmegaConf.merge(
        cfg.transfer, {"source_run": str(source), "online_run": str(online), "updates": updates}
    )
    offline = with_groups(cfg, mode="transfer", transfer=pairing)
    transfer_step(offline, root / f"transfer_{cfg.dynamics.name}")
    frozen = cfg.transfer_comparison.frozen_dynamics
    if frozen:
        if frozen == "pretrain":
            frozen = pretrain_once(trained, root / "dynamics")
        slot = OmegaConf.merge(group_option("dynamics", "frozen"), {"checkpoint": str(frozen)})
        transfer_step(with_groups(offline, dynamics=slot), root / "transfer_frozen")
    compared = [online, root / f"transfer_{cfg.dynamics.name}"]
    if frozen:
        compared.append(root / "transfer_frozen")
    if cfg.transfer_comparison.direct:
        compared.append(direct_step(cfg, source, root / "direct"))
    if cfg.transfer_comparison.hairpin_lead is not None:
        for folder in compared:
            hairpin_step(cfg, folder)
    _say(f"every step done in {root}")
    return root
