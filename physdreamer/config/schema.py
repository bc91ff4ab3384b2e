"""Typed schemas of the Hydra config (``docs/design.md`` §8), put in the ConfigStore by
:func:`physdreamer.config.register`.

``conf/config.yaml`` lists ``physdreamer_schema`` first in its defaults, so every YAML value is
merged into these dataclasses: a typo'd key or a wrong type fails at start, naming it. The
``model`` nodes carry ``_target_`` and are built with ``hydra.utils.instantiate``; their keys are
checked by the constructor they target when ``validate`` instantiates nothing but inspects them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from omegaconf import MISSING

EPISODE_STEPS = 500  # max_episode_steps of the registered simulator ids
HELD_SEGMENT = 25  # steps each held random action of the data-collection policies lasts


class Choice(str, Enum):
    """A string option that prints as its value (run folders read ``train``, not ``Mode.train``)."""

    def __str__(self) -> str:
        return self.value


class Mode(Choice):
    train = "train"
    eval = "eval"
    pretrain_dynamics = "pretrain_dynamics"
    transfer = "transfer"
    report = "report"
    transfer_comparison = "transfer_comparison"


class LoggerBackend(Choice):
    csv = "csv"
    wandb = "wandb"
    tensorboard = "tensorboard"
    none = "none"


class VelocityReward(Choice):
    learned = "learned"
    analytic = "analytic"


@dataclass
class RobotConf:
    name: str = MISSING
    env_id: str = MISSING
    n_beams: int = 256
    target_speed: float = MISSING


@dataclass
class PerturbationConf:
    name: str = MISSING
    damping_scale: float = 1.0
    current_speed: float = 0.0
    current_direction: float | None = None
    proprio_noise: float = 0.0
    laser_noise: float = 0.0
    laser_dropout: float = 0.0


@dataclass
class AgentConf:
    name: str = MISSING
    uses_dynamics: bool = MISSING
    model: Any = MISSING  # {_target_: ..., kwargs of the agent class}


@dataclass
class DynamicsConf:
    name: str = MISSING
    checkpoint: str | None = MISSING  # each option sets it (null, or ??? for frozen)
    train_every: int = 0  # learned only: world-model updates between dynamics training blocks
    train_steps: int = 0  # learned only: dynamics updates per block
    overshoot: int = 0  # learned only: steps of open-loop prior rollout x is also decoded along
    lr: float = 0.0
    model: Any = MISSING
    # frozen with checkpoint=pretrain only: the pretrained slot's settings, over learned.yaml's
    pretrain: Any = field(default_factory=dict)


@dataclass
class TransferConf:
    name: str = "none"
    source_robot: str | None = None
    source_run: str | None = MISSING  # each option sets it (null, or ??? for a pairing)
    online_run: str | None = None
    updates: int = 0


@dataclass
class LoggerConf:
    backend: LoggerBackend = LoggerBackend.csv
    project: str = "physdreamer"
    mode: str = "offline"


@dataclass
class TrainConf:
    env_steps: int = 50_000  # total environment steps, prefill included
    prefill_episodes: int = 5  # random-policy episodes before the first update
    prefill_hold: int = 1  # steps each uniform random prefill action is held (1: the authors')
    # random (the agent's own exploration only) | mixed: a diagnostic that prefills with the
    # scripted controller's demonstrations (half its segments held random actions)
    prefill_policy: str = "random"
    disk_reserve_mb: int = 256  # stop (checkpoint intact) before a write leaves less free
    updates_per_episode: int = 100  # train ratio: updates per 500 collected steps (paper: 100)
    model_warmup_updates: int = 0  # updates of the models alone after the prefill (0: none)
    # share of the replayed slices mirrored left-right (the robot's and the lidar's symmetry
    # about the forward axis: physdreamer.runs.replay.mirror_slices; 0: none)
    mirror_share: float = 0.0
    # share of the training episodes on a random lake with a wedge peninsula (envs.lakes.
    # peninsula_lake: a hairpin like the evaluation lake's, at random; 0: star-shaped lakes only)
    peninsula_share: float = 0.0
    # share of the training episodes spawned heading the other way along the line (shore on
    # the left; the evaluation spawns the shore on the right; 0: all the evaluation's way)
    spawn_reversed_share: float = 0.0
    batch_size: int = 16
    seq_len: int = 50
    replay_capacity: int = 1_000_000
    eval_every_episodes: int = 5
    checkpoint_every_updates: int = 100
    plots: bool = True


@dataclass
class LearnerConf:
    model_lr: float = 6e-4
    actor_lr: float = 8e-5
    value_lr: float = 8e-5
    grad_clip: float = 100.0
    # fp32 (exact) | bf16 (autocast; needs AVX-512-BF16 or AMX) | auto (bf16 where the CPU has it)
    precision: str = "fp32"


@dataclass
class CollectorConf:
    num_envs: int = 1  # simulators batched in one process (SerialEnv)


@dataclass
class EvalConf:
    episodes: int = 5
    warmup: int = 50  # steps of each episode left out of the statistics (docs/design.md §7)
    lake: str = "evaluation"
    max_steps: int = 500
    # mode=train: after training, the trained agent evaluated under each of these conditions
    # (what mode=eval writes: eval/eval_<condition>.*; one already there is skipped). An item
    # is a perturbation option's name (conf/perturbation/) or a mapping merged onto the option
    # its ``name`` names, e.g. {name: damping_x2, damping_scale: 3.0}
    conditions: list[Any] = field(default_factory=list)


@dataclass
class PretrainConf:
    # held: every 25-step segment a held uniform random action (task-agnostic excitation, no
    # controller; whole decisions of an action repeat that divides 25) | mixed: the scripted
    # controller with half of its 25-step segments replaced by a held uniform random action |
    # scripted | noisy (scripted + N(0, 0.3) on the actions) | random
    policy: str = "held"
    # std of Gaussian noise on the scripted controller's actions of scripted and mixed (clipped
    # to [-1, 1]; noisy keeps its 0.3): the step-to-step jitter a stochastic actor's thrust has
    action_noise: float = 0.0
    env_steps: int = 20_000
    updates: int = 3_000
    batch_size: int = 16
    seq_len: int = 50
    # decay of an exponential moving average of the weights, saved instead of the last
    # iterate (0: the last iterate; 0.999 over 9,000 updates: README, Fig. 2)
    weight_average: float = 0.0


@dataclass
class ReportConf:
    """``mode=report``: tables and figures over every run folder under ``dir``."""

    # the folder searched (recursively) for run folders; results.csv, results.md and the
    # figures are written into it
    dir: str | None = None
    # Fig. 2: open-loop proprio prediction (5 observed, 45 predicted) of each run's trained
    # dynamics slot on fresh sequences; false skips it (it builds every such agent)
    prediction: bool = True
    prediction_policy: str = "noisy"  # the test sequences' controller (a pretrain.policy)
    prediction_sequences: int = 16  # test sequences of 50 steps per robot and perturbation
    # further config keys (dotted; a prefix covers its subtree) never used to split runs into
    # groups, besides the bookkeeping keys of physdreamer.results.report.BOOKKEEPING
    ignore: list[str] = field(default_factory=list)


@dataclass
class TransferComparisonConf:
    """``mode=transfer_comparison`` (paper Fig. 5): besides the offline transfer with the
    ``dynamics`` slot, which further steps run (physdreamer/comparison.py)."""

    # a second offline transfer with a frozen pretrained dynamics model of the target robot
    # (the paper's setting): pretrain (mode=pretrain_dynamics in the folder), a dynamics.pt
    # path, or null (none)
    frozen_dynamics: str | None = "pretrain"
    # the source run's agent applied unchanged to the target robot (the paper: "completely
    # failed"), evaluated as a run folder of its own
    direct: bool = True
    # Fig. 5c: each compared agent once more (eval/hairpin.npz), spawned this many m of follow
    # line before the evaluation lake's sharpest turn, the hairpin; null: no such episode
    hairpin_lead: float | None = 12.0


@dataclass
class Config:
    mode: Mode = Mode.train
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda
    # torch intra-op threads of updates (acting runs on one); null: the job's CPU allocation
    # (SLURM_CPUS_PER_TASK under SLURM), else 2
    threads: int | None = None
    progress: bool | None = None  # tqdm bar; None = only when stdout is a TTY
    # without a bar (progress=false, or no TTY): a progress line every this many seconds (0: none)
    progress_every_s: float = 60.0
    resume: str | None = None  # a run folder to continue (train mode); it must exist
    # a run folder with a replay but no checkpoint.pt is refused (its replay is kept); true
    # discards that replay and the metrics and trains afresh there (no effect with a checkpoint)
    resume_fresh: bool = False
    run_dir: str | None = None  # eval mode: the run folder to evaluate
    # r_velocity in imagination: learned by the reward head (Dreamer v1), or analytic from the
    # imagined velocity x_hat (agents with a dynamics slot; the baselines always learn it)
    velocity_reward: VelocityReward = VelocityReward.learned
    robot: RobotConf = field(default_factory=RobotConf)
    perturbation: PerturbationConf = field(default_factory=PerturbationConf)
    agent: AgentConf = field(default_factory=AgentConf)
    dynamics: DynamicsConf = field(default_factory=DynamicsConf)
    transfer: TransferConf = field(default_factory=TransferConf)
    logger: LoggerConf = field(default_factory=LoggerConf)
    train: TrainConf = field(default_factory=TrainConf)
    learner: LearnerConf = field(default_factory=LearnerConf)
    collector: CollectorConf = field(default_factory=CollectorConf)
    eval: EvalConf = field(default_factory=EvalConf)
    pretrain: PretrainConf = field(default_factory=PretrainConf)
    report: ReportConf = field(default_factory=ReportConf)
    transfer_comparison: TransferComparisonConf = field(default_factory=TransferComparisonConf)


