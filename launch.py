"""The one entry point: ``python launch.py [group=option ...] [key=value ...]`` (docs/design.md §1),
also installed as the ``physdreamer`` command.

Checks the command line's keys against the schema, lets Hydra compose the config (validated
before the run folder exists: ``physdreamer.config.checks.LaunchCheck``), then dispatches on
``mode``: train (default), eval, pretrain_dynamics, transfer, transfer_comparison, report.
Each run writes into its own Hydra run folder under ``outputs/``.
"""

from __future__ import annotations

from physdreamer.runs.cli import main

if __name__ == "__main__":
    main()
