"""No evaluation replaces a different one: another lake is another file, other protocol
settings under the same name are refused; ``mode=report`` reads every one."""

from __future__ import annotations

import csv
from pathlib import Path

from conftest import launch, ok

SMALL = ("eval.episodes=1", "eval.max_steps=60", "eval.warmup=10")


def test_one_run_evaluated_on_two_lakes_keeps_both_and_the_report_reads_both(tmp_path: Path):
    run = tmp_path / "run"
    ok(launch("experiment=smoke", "train.plots=false", f"hydra.run.dir={run}"))
    evaluate = ("mode=eval", f"run_dir={run}", *SMALL)
    ok(launch(*evaluate, f"hydra.run.dir={tmp_path}/e1"))
    ok(launch(*evaluate, "eval.lake=held_out", f"hydra.run.dir={tmp_path}/e2"))
    for name in ("eval_nominal", "eval_nominal@lake=held_out"):
        for suffix in (".json", ".npz", ".settings.yaml"):
            assert (run / "eval" / f"{name}{suffix}").is_file(), name + suffix
    # the same condition measured otherwise is refused, in one line, the file kept
    before = (run / "eval" / "eval_nominal.json").stat().st_mtime_ns
    refused = launch(*evaluate, "eval.episodes=2", f"hydra.run.dir={tmp_path}/e3")
    assert refused.returncode == 1
    assert "was measured with episodes=1; this evaluation has episodes=2" in refused.stderr
    assert (run / "eval" / "eval_nominal.json").stat().st_mtime_ns == before
    ok(launch("mode=report", f"report.dir={run}", "report.prediction=false",
              f"hydra.run.dir={tmp_path}/r"))
    with open(run / "results.csv", newline="") as file:
        conditions = {row["condition"] for row in csv.DictReader(file)}
    assert {"nominal", "nominal@lake=held_out"} <= conditions
