"""``mode=report report.dir=<folder>``: the results table and the paper's figures over every run
folder under a folder (searched recursively): reading the run folders (``folders.py``), the
tables (``tables.py``) and the figures (``figures.py``). It reads what runs wrote and simulates
nothing: Fig. 2's prediction errors are computed on the run side
(:func:`physdreamer.runs.prediction.predict_runs`, which ``mode=report`` calls first).

Written into the folder: ``results.csv``, ``results.md`` (also printed; with a table of the
runs' hairpin episodes, ``eval/hairpin.npz``, where there are any), ``fig4_robustness.png``,
``fig5_transfer.png`` (transfer runs only), ``fig2_prediction.png`` and ``fig2_prediction.csv``
(runs with a dynamics slot; ``report.prediction=false`` skips them).
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from physdreamer.results.figures import prediction_figure, robustness_figure, transfer_comparison
from physdreamer.results.folders import (
    Evaluation,
    ReportError,
    RunFolder,
    load_runs,
    run_evaluations,
)
from physdreamer.results.tables import (
    assign_groups,
    cells,
    hairpin_markdown,
    result_rows,
    results_markdown,
    write_csv,
)


def evaluated_runs(
    report: DictConfig, say: bool = True
) -> list[tuple[RunFolder, list[Evaluation]]]:
    """The run folders under ``report.dir`` that hold a policy's evaluation (``say``: a printed
    line for each one without), each with its evaluations: ``[(run, evaluations)]``."""
    root = Path(report.dir)
    runs = load_runs(root, report.get("ignore") or ())
    runs = [r for r in runs if r.mode != "pretrain_dynamics"]  # a dynamics model, no policy
    out = []
    for run in runs:
        found = run_evaluations(run)
        if found:
            out.append((run, found))
        elif say:
            print(f"[report] {run.path}: no evaluation yet, left out")
    if not out:
        raise ReportError(f"none of the {len(runs)} run folders under {root} has an evaluation")
    return out


def write_report(report: DictConfig) -> Path:
    """The report of ``report.dir`` (``report``: the ``report`` config node): results.csv,
    results.md (printed too), fig4_robustness.png, fig5_transfer.png (transfer runs only),
    fig2_prediction.{png,csv} (``report.prediction``: from the prediction errors the runs
    hold); returns the folder."""
    root = Path(report.dir)
    found = evaluated_runs(report)
    evaluated = [run for run, _ in found]
    evaluations = [e for _, run_evaluations_ in found for e in run_evaluations_]
    groups, labels = assign_groups(evaluated, evaluations)
    for (name, condition), members in cells(evaluations, groups).items():
        seeds = [e.run.seed for e in members]
        for seed in sorted({s for s in seeds if seeds.count(s) > 1}):
            print(
                f"[report] warning: {name} / {condition}: seed {seed} is in {seeds.count(seed)} "
                "run folders (same config): counted as separate samples"
            )
    written = [write_csv(root / "results.csv", result_rows(evaluations, groups, root))]
    table = results_markdown(evaluations, groups, labels, root) + hairpin_markdown(
        evaluated, groups
    )
    (root / "results.md").write_text(table)
    print(table)
    written += [
        root / "results.md",
        robustness_figure(evaluations, groups, root / "fig4_robustness.png"),
    ]
    written.append(transfer_comparison(evaluations, groups, root / "fig5_transfer.png"))
    if report.get("prediction", True):
        policy = str(report.get("prediction_policy", "noisy"))
        if prediction_figure(evaluated, groups, root, policy):
            written += [root / "fig2_prediction.csv", root / "fig2_prediction.png"]
        else:
            print("[report] Fig. 2: no training run with a dynamics slot and a checkpoint")
    names = ", ".join(p.name for p in written if p is not None)
    print(f"[report] wrote {names} into {root}")
    return root
