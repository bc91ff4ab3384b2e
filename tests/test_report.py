"""``mode=report`` over real tiny run folders (the ``smoke`` preset): two seeds trained under
nominal and evaluated by ``mode=eval`` under ``damping_x2`` (the paper's protocol), two runs with
another horizon, one offline transfer run; then the tables and figures of the report."""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from conftest import compose_cfg, launch, ok
from omegaconf import OmegaConf

from physdreamer.config import ReportConf, validate
from physdreamer.results.curves import learning_curves, metric_family
from physdreamer.results.folders import METRICS, Evaluation, ReportError, load_run, read_metrics
from physdreamer.results.report import write_report
from physdreamer.results.tables import assign_groups, splitting_keys
from physdreamer.runs.evaluate import summarize
from physdreamer.runs.modes import MODES, evaluate_run

#: one episode of training, a 60-step evaluation, one thread
FAST = (
    "experiment=smoke",
    "train.env_steps=500",
    "train.replay_capacity=1000",
    "eval.max_steps=60",
    "threads=1",
    "progress=false",
    "train.plots=false",
)
GROUP = "physdreamer"


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def assert_picture(path: Path) -> None:
    """A PNG with something drawn on it: several colours, not one flat background."""
    assert path.is_file(), path
    image = matplotlib.image.imread(path)
    assert image.shape[0] > 200 and image.shape[1] > 200
    assert len(np.unique(image.reshape(-1, image.shape[-1]), axis=0)) > 20


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    """``root/runs/h{5,4}/s{0,1}``: horizons 5 and 4 (seeds 0, 1) trained under nominal, the
    horizon-5 runs evaluated by ``mode=eval`` under damping_x2 too; ``root/transfer/s0``: the
    Heron h5/s0 run transferred to the Husky. Hydra's own job folders lie inside ``root``."""
    root = tmp_path_factory.mktemp("report")
    ok(launch(
        "-m",
        *FAST,
        "dynamics=learned",
        "seed=0,1",
        "agent.model.horizon=5,4",
        f"hydra.sweep.dir={root}/runs",
        "hydra.sweep.subdir=h${agent.model.horizon}/s${seed}",
    ))
    for seed in (0, 1):  # mode=eval in this process (launch.py calls the same function)
        cfg = compose_cfg(
            "mode=eval",
            f"run_dir={root}/runs/h5/s{seed}",
            "perturbation=damping_x2",
            "eval.episodes=2",
            "eval.max_steps=40",
            "eval.warmup=5",
        )
        validate(cfg)
        evaluate_run(cfg, root / "eval_job")
    ok(launch(
        *FAST,
        "mode=transfer",
        "transfer=heron_to_husky",
        "robot=husky",
        "robot.n_beams=64",
        "dynamics=analytic",
        f"transfer.source_run={root}/runs/h5/s0",
        f"hydra.run.dir={root}/transfer/s0",
    ))
    return root


@pytest.fixture(scope="module")
def main_report(folder: Path) -> tuple[Path, str]:
    """``python launch.py mode=report report.dir=root/runs/h5``: the folder and its stdout."""
    main = folder / "runs" / "h5"
    result = ok(launch("mode=report", f"report.dir={main}", f"hydra.run.dir={folder}/report_job"))
    return main, result.stdout


def test_results_csv_has_a_row_per_condition_seed_and_metric(main_report):
    main, _ = main_report
    table = rows(main / "results.csv")
    keys = {(r["group"], r["condition"], r["seed"], r["metric"]) for r in table}
    expected = {
        (GROUP, c, s, m)
        for c in ("nominal", "damping_x2")
        for s in ("0", "1", "all")
        for m in METRICS
    }
    assert keys == expected and len(table) == len(expected)
    assert {(r["agent"], r["dynamics"], r["robot"]) for r in table} == {
        ("physdreamer", "learned", "heron")
    }
    for seed in (0, 1):
        run = main / f"s{seed}"
        by_metric = {(r["condition"], r["metric"]): r for r in table if r["seed"] == str(seed)}
        # nominal: the run's final evaluation, as train.py logged it (6 significant digits)
        logged = {m["name"]: m["value"] for m in read_metrics(run / "metrics.csv")}
        nominal = by_metric["nominal", "reward_distance"]
        assert nominal["source"] == f"s{seed}/eval/step_000500.npz"
        for stat in ("mean", "std", "q10", "q90"):
            assert float(nominal[stat]) == pytest.approx(
                logged[f"eval/reward_distance_{stat}"], rel=1e-4, abs=1e-6
            )
        assert int(nominal["n_steps"]) == 60 - 10  # smoke's warm-up of 10 steps
        # damping_x2: mode=eval's npz with its own warm-up (5) and episodes (2)
        damped = by_metric["damping_x2", "reward_velocity"]
        stats = json.loads((run / "eval" / "eval_damping_x2.json").read_text())
        assert float(damped["mean"]) == pytest.approx(stats["eval/reward_velocity_mean"])
        assert float(damped["q90"]) == pytest.approx(stats["eval/reward_velocity_q90"])
        assert (int(damped["n_steps"]), int(damped["episodes"])) == (2 * (40 - 5), 2)


def test_pooled_rows_come_from_the_steps_of_every_seed(main_report):
    main, _ = main_report
    table = rows(main / "results.csv")
    arrays = [dict(np.load(main / f"s{s}" / "eval" / "eval_damping_x2.npz")) for s in (0, 1)]
    steps = np.concatenate([a["reward_velocity"][:, 5:].ravel() for a in arrays])
    pooled = next(
        r
        for r in table
        if (r["condition"], r["seed"], r["metric"]) == ("damping_x2", "all", "reward_velocity")
    )
    assert int(pooled["n_steps"]) == len(steps) == 140
    assert float(pooled["q10"]) == pytest.approx(np.quantile(steps, 0.1))
    assert float(pooled["std"]) == pytest.approx(steps.std())
    # the per-step pool is what summarize gives on the episodes stacked
    stacked = {k: np.concatenate([a[k] for a in arrays]) for k in arrays[0]}
    assert float(pooled["mean"]) == pytest.approx(summarize(stacked, 5)["reward_velocity_mean"])


def test_results_md_is_a_group_by_condition_table_with_seed_medians(main_report):
    main, stdout = main_report
    text = (main / "results.md").read_text()
    assert text.strip() in stdout
    lines = [line for line in text.splitlines() if line.startswith("|")]
    assert lines[0] == "| group | nominal | damping_x2 |" and len(lines) == 3
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells[0] == GROUP and all("n=2" in c for c in cells[1:])
    means = [
        float(r["mean"])
        for r in rows(main / "results.csv")
        if (r["condition"], r["metric"]) == ("nominal", "reward_velocity") and r["seed"] != "all"
    ]
    assert f"r_v {np.median(means):.2f} [{min(means):.2f}, {max(means):.2f}]" in cells[1]


def test_figures_exist_and_fig5_only_with_transfer_runs(main_report):
    main, _ = main_report
    assert_picture(main / "fig4_robustness.png")
    assert_picture(main / "fig2_prediction.png")
    assert not (main / "fig5_transfer.png").exists()


def test_fig2_prediction_compares_each_run_with_constant_velocity(main_report):
    main, _ = main_report
    table = rows(main / "fig2_prediction.csv")
    assert sorted((r["run"], r["component"]) for r in table) == sorted(
        (f"s{s}", c) for s in (0, 1) for c in "uvr"
    )
    for r in table:
        model, constant = float(r["model_error"]), float(r["constant_error"])
        assert model > 0 and constant > 0  # a trained-for-4-updates model errs, and so does it
        assert float(r["ratio"]) == pytest.approx(model / constant)
    # the same fresh test sequences for both runs: one constant-velocity error per component
    assert len({(r["component"], r["constant_error"]) for r in table}) == 3


def test_runs_differing_in_a_config_value_are_two_named_groups(folder: Path, tmp_path: Path):
    for run in (folder / "runs" / "h5" / "s0", folder / "runs" / "h4" / "s0"):
        shutil.copytree(run, tmp_path / run.parent.name, ignore=shutil.ignore_patterns("replay"))
    write_report(OmegaConf.structured(ReportConf(dir=str(tmp_path), prediction=False)))
    table = rows(tmp_path / "results.csv")
    ignored = ReportConf(dir=str(tmp_path), prediction=False, ignore=["agent.model"])
    write_report(OmegaConf.structured(ignored))  # report.ignore: pooled, on purpose
    assert {r["group"] for r in rows(tmp_path / "results.csv")} == {"physdreamer"}
    assert {r["group"] for r in table} == {
        "physdreamer[agent.model.horizon=5]",
        "physdreamer[agent.model.horizon=4]",
    }
    for r in table:  # the splitting key is a column too
        assert r["group"].endswith(f"horizon={r['agent.model.horizon']}]")
    assert_picture(tmp_path / "fig4_robustness.png")


def test_whole_folder_groups_train_and_transfer_runs_and_draws_fig5(folder: Path):
    write_report(OmegaConf.structured(ReportConf(dir=str(folder), prediction=False)))
    table = rows(folder / "results.csv")
    cells = {(r["group"], r["condition"], r["seed"]) for r in table if r["metric"] == "reward"}
    trained = "physdreamer[mode=train,robot=heron,dynamics=learned,transfer=none,"
    transferred = (
        "physdreamer[mode=transfer,robot=husky,dynamics=analytic,transfer=heron_to_husky,"
        "agent.model.horizon=5]"  # the source run's agent
    )
    assert cells == {
        *(
            (f"{trained}agent.model.horizon=5]", c, s)
            for c in ("nominal", "damping_x2")
            for s in ("0", "1", "all")
        ),
        *((f"{trained}agent.model.horizon=4]", "nominal", s) for s in ("0", "1", "all")),
        *((transferred, "nominal", s) for s in ("0", "all")),
    }
    transfer_row = next(r for r in table if r["group"] == transferred)
    assert transfer_row["source"] == "transfer/s0/eval/transfer.npz"
    assert transfer_row["robot"] == "husky" and transfer_row["mode"] == "transfer"
    assert "| – |" in (folder / "results.md").read_text()  # horizon 4 never saw damping_x2
    assert_picture(folder / "fig5_transfer.png")
    assert not (folder / "fig2_prediction.csv").exists()  # report.prediction=false


def test_a_named_config_group_stands_for_the_keys_it_determines():
    learned = {"dynamics.name": "learned", "dynamics.lr": 2e-4, "dynamics.model.stoch": 5}
    analytic = {"dynamics.name": "analytic", "dynamics.lr": 0.0, "dynamics.model.robot": "heron"}
    assert splitting_keys([learned, analytic]) == ["dynamics.name"]
    smaller = learned | {"dynamics.model.stoch": 4}  # varies among the learned runs: kept
    assert splitting_keys([learned, analytic, smaller]) == [
        "dynamics.name",
        "dynamics.model.stoch",
    ]


@pytest.mark.parametrize(
    ("group", "key", "setting"),
    [
        ("dynamics", "overshoot", "45"),
        ("agent.model", "laser_nearest", "true"),
        ("train", "peninsula_share", "0.5"),
    ],
)
def test_a_key_an_older_run_lacks_takes_its_options_default(
    tmp_path: Path, group: str, key: str, setting: str
):
    """A run saved before a key of its dynamics or agent option or of the train schema existed
    (``dynamics.overshoot``, ``agent.model.laser_nearest``, ``train.peninsula_share``) groups
    with one at the default, not with one that sets it."""
    dotted = f"{group}.{key}"
    for name, overrides in (("old", ()), ("new", ()), ("set", (f"{dotted}={setting}",))):
        cfg = compose_cfg("experiment=smoke", "dynamics=learned", *overrides)
        if name == "old":
            cfg = OmegaConf.create(OmegaConf.to_container(cfg))  # as a file holds it
            del OmegaConf.select(cfg, group)[key]
        (tmp_path / name / ".hydra").mkdir(parents=True)
        OmegaConf.save(cfg, tmp_path / name / ".hydra" / "config.yaml")
    old, new, other = (load_run(tmp_path / n) for n in ("old", "new", "set"))
    assert old.flat[dotted] == new.flat[dotted]
    assert splitting_keys([old.flat, new.flat]) == []
    assert splitting_keys([old.flat, new.flat, other.flat]) == [dotted]


def group_names(tmp_path: Path, runs: dict[str, tuple[str, ...]], evaluated: dict) -> set:
    """The group names of run folders composed from ``runs[name]`` overrides (configs only),
    each evaluated under the conditions ``evaluated[name]``."""
    folders = {}
    for name, overrides in runs.items():
        (tmp_path / name / ".hydra").mkdir(parents=True)
        OmegaConf.save(
            compose_cfg("experiment=smoke", *overrides), tmp_path / name / ".hydra" / "config.yaml"
        )
        folders[name] = load_run(tmp_path / name)
    evaluations = [
        Evaluation(folders[name], condition, tmp_path / name, None, {})
        for name, conditions in evaluated.items()
        for condition in conditions
    ]
    groups, _ = assign_groups(list(folders.values()), evaluations)
    return {g.name for g in groups.values()}


def test_groups_of_agents_slots_and_training_perturbations(tmp_path: Path):
    runs = {
        "pd": ("agent=physdreamer", "dynamics=learned"),
        "pd_damped": ("agent=physdreamer", "dynamics=learned", "perturbation=damping_x2", "seed=1"),
        "pd_analytic": ("agent=physdreamer", "dynamics=analytic"),
        "dreamer": ("agent=dreamer", "seed=2"),
    }
    # each evaluated under its training perturbation only: that is the condition, no split;
    # a baseline has no dynamics slot, so the slot names no group of it
    own = {
        "pd": ["nominal"],
        "pd_damped": ["damping_x2"],
        "pd_analytic": ["nominal"],
        "dreamer": ["nominal"],
    }
    assert group_names(tmp_path / "a", runs, own) == {
        "physdreamer[dynamics=learned]",
        "physdreamer[dynamics=analytic]",
        "dreamer",
    }
    # once a nominal run is evaluated under damping_x2 too, the training perturbation splits
    two = {"pd": runs["pd"], "pd_damped": runs["pd_damped"]}
    crossed = {"pd": ["nominal", "damping_x2"], "pd_damped": ["damping_x2"]}
    assert group_names(tmp_path / "b", two, crossed) == {
        "physdreamer[train_perturbation=nominal]",
        "physdreamer[train_perturbation=damping_x2]",
    }
    assert group_names(tmp_path / "c", two, {"pd": ["nominal"], "pd_damped": ["damping_x2"]}) == {
        "physdreamer"
    }


def test_frozen_runs_of_several_seeds_pool_although_each_has_its_own_checkpoint(tmp_path: Path):
    """Each seed's frozen slot is its own pretrained file (the Fig. 5 preset's ``dynamics/``):
    the path is bookkeeping, in ``dynamics.checkpoint`` and in the model node that copies it."""
    frozen = ("agent=physdreamer", "dynamics=frozen")
    runs = {
        f"s{seed}": (*frozen, f"seed={seed}", f"dynamics.checkpoint=/runs/s{seed}/dynamics.pt")
        for seed in (0, 1)
    }
    runs["analytic"] = ("agent=physdreamer", "dynamics=analytic")
    evaluated = {name: ["nominal"] for name in runs}
    assert group_names(tmp_path, runs, evaluated) == {
        "physdreamer[dynamics=frozen]",
        "physdreamer[dynamics=analytic]",
    }


def test_a_folder_without_run_folders_is_a_clear_error(tmp_path: Path):
    (tmp_path / "job" / ".hydra").mkdir(parents=True)  # a job folder is no run folder
    (tmp_path / "job" / ".hydra" / "config.yaml").write_text("mode: report\n")
    with pytest.raises(ReportError, match="holds no run folders"):
        write_report(OmegaConf.structured(ReportConf(dir=str(tmp_path))))
    cfg = compose_cfg("mode=report", f"report.dir={tmp_path}")
    validate(cfg)
    with pytest.raises(SystemExit) as exit_:  # what launch.py's process exits with: no traceback
        MODES["report"](cfg, tmp_path / "job")
    assert str(exit_.value) == (
        f"report error: {tmp_path} holds no run folders (a folder with .hydra/config.yaml and "
        "metrics.csv or eval/*.json); point report.dir at outputs/, a multirun folder or a run "
        "folder"
    )


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("report.dir=null", "mode=report needs report.dir=<a folder holding run folders"),
        ("report.dir=", "mode=report needs report.dir="),
        ("report.dir=/no/such/folder", "report.dir=/no/such/folder: no such folder"),
    ],
)
def test_a_missing_or_empty_report_dir_is_a_config_error(override: str, message: str):
    cfg = compose_cfg("mode=report", override)
    with pytest.raises(ValueError, match=re.escape(message)):
        validate(cfg)


def test_learning_curves_give_each_loss_its_own_panel(folder: Path, tmp_path: Path):
    names = {row["name"] for row in read_metrics(folder / "runs" / "h4" / "s0" / "metrics.csv")}
    losses = sorted(n for n in names if n.startswith("train/loss"))
    families = {metric_family(n) for n in losses}
    assert len(families) == len(losses) >= 5  # no two losses share an axis (value vs reco)
    assert metric_family("train/grad_norm_model") == metric_family("train/grad_norm_value")
    assert metric_family("eval/reward_distance_mean") != metric_family("eval/reward_velocity_mean")
    assert_picture(
        learning_curves(folder / "runs" / "h4" / "s0" / "metrics.csv", tmp_path / "lc.png")
    )
