"""The Hydra config: schemas, validation, resume checks, run-folder configs, condition names."""

from physdreamer.config.schema import *  # noqa: F401,F403
