"""The paper's figures over the tables' groups: Fig. 4 (robustness: a box per group and
condition), Fig. 5 (transfer: boxes and paths on the evaluation lake) and Fig. 2 (open-loop
prediction, from the errors runs wrote: :func:`physdreamer.results.folders.prediction_file`)."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from physdreamer.results.folders import HAIRPIN, METRICS, Evaluation, RunFolder, prediction_file
from physdreamer.results.plots import prediction_errors_plot, robustness_boxplot, transfer_figure
from physdreamer.results.style import order_groups, seeds_note, short_group_name
from physdreamer.results.tables import Group, cells, order_conditions, write_csv


def display_names(groups: Mapping[Path, Group]) -> dict[str, str]:
    """Each group's name → its name in figures (:func:`short_group_name`); a name that two
    groups would share stays the group's own."""
    short = {g.name: short_group_name(g.agent, g.values) for g in groups.values()}
    taken = list(short.values())
    return {name: s if taken.count(s) == 1 else name for name, s in short.items()}


def pooled_steps(members: list[Evaluation]) -> dict[str, np.ndarray]:
    """Each metric's per-step values of ``members`` concatenated (those that have them)."""
    with_steps = [e.steps for e in members if e.steps]
    return {
        m: np.concatenate([s[m] for s in with_steps])
        for m in METRICS
        if with_steps and all(m in s for s in with_steps)
    }


def robustness_figure(
    evaluations: list[Evaluation], groups: Mapping[Path, Group], path: Path
) -> Path:
    """Fig. 4: per condition a box per group (named by :func:`display_names`, in
    :func:`order_groups`' order), over every seed's steps; the number of seeds in the title."""
    names = display_names(groups)
    steps: dict[str, dict[str, dict[str, np.ndarray]]] = defaultdict(dict)
    seeds: dict[str, set] = defaultdict(set)
    for (name, condition), members in cells(evaluations, groups).items():
        pooled = pooled_steps(members)
        if pooled:
            steps[condition][names[name]] = pooled
            seeds[names[name]] |= {e.run.seed for e in members if e.steps}
    order = order_groups(g for c in steps.values() for g in c)
    ordered = {c: {g: steps[c][g] for g in order if g in steps[c]} for c in order_conditions(steps)}
    note = seeds_note({g: len(s) for g, s in seeds.items()})
    return robustness_boxplot(ordered, path, seeds=note)


def with_hairpin(evaluation: Evaluation) -> np.ndarray:
    """The evaluation's paths ``[episodes, T, 3]`` and, where its run has one, the episode
    through the hairpin (``eval/hairpin.npz`` of ``mode=transfer_comparison``) after them."""
    hairpin = evaluation.run.path / HAIRPIN
    if not hairpin.is_file():
        return evaluation.pose
    with np.load(hairpin) as npz:
        extra = npz["pose"]
    steps = min(extra.shape[1], evaluation.pose.shape[1])
    return np.concatenate([evaluation.pose[:, :steps], extra[:, :steps]])


def transfer_comparison(
    evaluations: list[Evaluation], groups: Mapping[Path, Group], path: Path
) -> Path | None:
    """Fig. 5, when there are transfer runs: their groups and every other group on the same
    robot and condition, boxes over every seed's steps, and each one's lowest seed's paths on
    the evaluation lake (with its hairpin episode, :func:`with_hairpin`). None without
    transfer runs."""
    import envs

    targets = {(e.run.robot, e.condition) for e in evaluations if e.run.mode == "transfer"}
    if not targets:
        return None
    several = len({c for _, c in targets}) > 1
    names = display_names(groups)
    steps, poses, seeds = {}, {}, {}
    for (name, condition), members in cells(evaluations, groups).items():
        members = [e for e in members if (e.run.robot, e.condition) in targets]
        pooled = pooled_steps(members)
        if not pooled:
            continue
        label = f"{names[name]} / {condition}" if several else names[name]
        steps[label] = pooled
        seeds[label] = len({e.run.seed for e in members if e.steps})
        shown = [e for e in members if e.pose is not None and e.lake == "evaluation"]
        if shown:
            poses[label] = with_hairpin(shown[0])
    order = order_groups(steps)
    robots = " / ".join(sorted({r for r, _ in targets}))
    lake = envs.evaluation_lake()
    return transfer_figure(
        {g: steps[g] for g in order},
        {g: poses[g] for g in order if g in poses},
        lake.shore,
        lake.follow_line,
        path,
        seeds=seeds_note(seeds),
        title=f"Transfer to the {robots.capitalize()}: reward components per step",
    )


def prediction_figure(
    runs: list[RunFolder], groups: Mapping[Path, Group], root: Path, policy: str = "noisy"
) -> list[dict[str, Any]]:
    """Fig. 2 from the prediction errors the runs hold (:func:`prediction_file` of ``policy``:
    each training run with a dynamics slot, its open-loop error, 5 observed and 45 predicted,
    per component): writes ``fig2_prediction.csv`` (columns group, run, seed, robot, dynamics,
    condition, test_policy, component, model_error, constant_error, ratio) and
    ``fig2_prediction.png`` (error per predicted step, mean over each group's runs). Returns
    the rows ([] and no files when no run holds such errors)."""
    rows: list[dict[str, Any]] = []
    curves: dict[str, list[np.ndarray]] = defaultdict(list)
    constants: dict[str, np.ndarray] = {}
    for run in runs:
        path = run.path / prediction_file(policy)
        if not path.is_file():
            continue
        with np.load(path) as npz:
            errors = {k: npz[k] for k in npz.files}
        name = groups[run.path].name
        curves[name].append(errors["model_curve"])
        constants[f"constant velocity ({run.robot}, {run.perturbation})"] = errors["constant_curve"]
        for i, c in enumerate("uvr"):
            rows.append(
                {
                    "group": name,
                    "run": str(run.path.relative_to(root)),
                    "seed": run.seed,
                    "robot": run.robot,
                    "dynamics": run.dynamics,
                    "condition": run.perturbation,
                    "test_policy": policy,
                    "component": c,
                    "model_error": float(errors["model_error"][i]),
                    "constant_error": float(errors["constant_error"][i]),
                    "ratio": float(errors["ratio"][i]),
                }
            )
    if rows:
        write_csv(root / "fig2_prediction.csv", rows)
        prediction_errors_plot(
            {f"{name} (n={len(c)})": np.mean(c, 0) for name, c in curves.items()},
            constants,
            root / "fig2_prediction.png",
        )
    return rows
