"""Hydra callbacks of the figure presets (``hydra.callbacks`` in conf/experiment/fig*.yaml)."""

from __future__ import annotations

from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from physdreamer.config import ReportConf


class ReportWhenDone(Callback):
    """``mode=report`` over the multirun's sweep folder once every member has returned: Hydra
    calls ``on_multirun_end`` in the launching process after the basic, joblib and submitit
    launchers have their jobs' results, and not at all when a member failed (rerun the command:
    finished members are skipped, and the report follows). The ``report`` options of the command
    apply (``report.prediction=false`` ...), but ``report.dir`` is the sweep folder."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        from physdreamer.results.report import ReportError
        from physdreamer.runs.modes import full_report

        options = OmegaConf.merge(
            OmegaConf.structured(ReportConf), config.report, {"dir": str(config.hydra.sweep.dir)}
        )
        try:
            full_report(options)
        except ReportError as error:
            print(f"[report] {error}")
