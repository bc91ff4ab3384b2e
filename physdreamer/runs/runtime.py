"""Process-level helpers of long runs: graceful SIGTERM/SIGINT, progress bars, seeding."""

from __future__ import annotations

import os
import random
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

import numpy as np
import torch
from tqdm.auto import tqdm


class GracefulStop:
    """SIGTERM/SIGINT turned into a flag (``requested``), so a loop can checkpoint and exit;
    ``install()``/``restore()`` or a context manager.

    A SIGINT while stopping restores the default behaviour (a hard interrupt: a second Ctrl-C).
    A repeated SIGTERM is ignored: the same stop often arrives twice, from a parent and through
    the process group (``timeout ... make run``), and a scheduler that will not wait sends
    SIGKILL. After checkpointing, :meth:`exit_if_requested` exits with ``128 + signal`` (143
    for SIGTERM), the shell's convention, so a scheduler can tell a stopped run from a finished
    one."""

    def __init__(self) -> None:
        self.requested = False
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            if signum == signal.SIGTERM:
                return  # the same stop delivered again: still checkpointing
            signal.signal(signum, self._previous.get(signum, signal.SIG_DFL))
            raise KeyboardInterrupt
        self.requested, self.signum = True, signum
        print(
            f"\n[physdreamer] {signal.Signals(signum).name}: checkpointing, then exiting",
            file=sys.stderr,
            flush=True,
        )

    def exit_if_requested(self, where: str) -> None:
        """``SystemExit(128 + signal)`` with a message saying ``where`` the run stopped."""
        if self.requested:
            name = signal.Signals(self.signum).name
            print(f"[physdreamer] stopped by {name} at {where}", file=sys.stderr, flush=True)
            raise SystemExit(128 + self.signum)

    def install(self) -> GracefulStop:
        for sig in (signal.SIGTERM, signal.SIGINT):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def __enter__(self) -> GracefulStop:
        return self.install()

    def __exit__(self, *exc) -> None:
        self.restore()


def progress(total: int, desc: str, enabled: bool | None, initial: int = 0) -> tqdm:
    """A tqdm bar; ``enabled=None`` shows it only when stdout is a TTY (not under joblib,
    submitit or CI)."""
    disable = not sys.stdout.isatty() if enabled is None else not enabled
    return tqdm(
        total=total, initial=initial, desc=desc, disable=disable, dynamic_ncols=True, unit="step"
    )


#: torch threads of updates where neither ``threads`` nor a scheduler's allocation says
DEFAULT_THREADS = 2


def job_threads(threads: int | None) -> int:
    """The torch threads of updates: ``threads`` when set, else the CPUs the scheduler gave the
    job (``SLURM_CPUS_PER_TASK``), else :data:`DEFAULT_THREADS` (at most the CPUs this process
    may use)."""
    if threads is not None:
        return int(threads)
    allocated = os.environ.get("SLURM_CPUS_PER_TASK", "")
    if allocated.isdigit() and int(allocated) > 0:
        return int(allocated)
    return max(1, min(DEFAULT_THREADS, len(os.sched_getaffinity(0))))


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run a block with ``n`` torch intra-op threads. Acting on one observation is fastest on
    one thread (measured: 2 ms vs 43 ms per policy step with 2 threads on a busy 2-core CPU);
    batched updates use the configured ``threads``."""
    previous = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
