"""Process-level helpers of long runs: graceful SIGTERM/SIGINT, progress bars and report lines,
the threads of a job, seeding."""

from __future__ import annotations

import os
import random
import signal
import sys
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

import numpy as np
import torch
from tqdm.auto import tqdm


def submitit_signal() -> int | None:
    """The signal on which submitit requeues this job (its scheduler's time-limit and
    preemption warning: ``SUBMITIT_PREEMPT_SIGNAL``, USR2 unless set) when this process is a
    submitit job (``SUBMITIT_EXECUTOR`` set), else None."""
    if not os.environ.get("SUBMITIT_EXECUTOR"):
        return None
    return getattr(signal, "SIG" + os.environ.get("SUBMITIT_PREEMPT_SIGNAL", "USR2"))


class GracefulStop:
    """SIGTERM/SIGINT (and, in a submitit job, its requeue signal) turned into a flag
    (``requested``), so a loop can checkpoint and exit; ``install()``/``restore()`` or a
    context manager.

    A SIGINT while stopping restores the default behaviour (a hard interrupt: a second Ctrl-C).
    A repeated SIGTERM (or requeue signal) is ignored: the same stop often arrives twice, from a
    parent and through the process group (``timeout ... make run``), and a scheduler that will
    not wait sends SIGKILL. After checkpointing, :meth:`exit_if_requested` exits with ``128 +
    signal`` (143 for SIGTERM), the shell's convention, so a scheduler can tell a stopped run
    from a finished one. On submitit's requeue signal it hands over instead, after the
    checkpoint, to submitit's own handler, which requeues the job (the same folder: it resumes)
    and exits.
    """

    def __init__(self) -> None:
        self.requested = False
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            if signum in (signal.SIGTERM, submitit_signal()):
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
            requeue = self._previous.get(self.signum)
            if self.signum == submitit_signal() and callable(requeue):
                requeue(self.signum, None)  # submitit: requeue this job, then exit
            raise SystemExit(128 + self.signum)

    def install(self) -> GracefulStop:
        signals = (signal.SIGTERM, signal.SIGINT, submitit_signal())
        for sig in dict.fromkeys(s for s in signals if s is not None):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def __enter__(self) -> GracefulStop:
        return self.install()

    def __exit__(self, *exc) -> None:
        self.restore()


class ProgressLines:
    """A progress report for logs (no TTY: ``nohup``, a scheduler, CI): one line every
    ``every_s`` seconds of wall time, with the count, the last ``set_postfix`` values, the
    elapsed time and an estimate of the time left at the rate of the last ``window`` reports
    (a run's prefill steps come much faster than its training steps); the methods of a tqdm
    bar that the loops use."""

    def __init__(
        self, total: int, desc: str, every_s: float, initial: int = 0, window: int = 10
    ) -> None:
        self.total, self.desc, self.every_s = total, desc, every_s
        self.n = initial
        self.started = time.monotonic()
        self.postfix: dict[str, object] = {}
        # (time, count) of the start and the last reports: the rate of the time left
        self.recent: deque[tuple[float, int]] = deque([(self.started, initial)], maxlen=window)

    def update(self, n: int = 1) -> None:
        self.n += n
        self._maybe_report()

    def set_postfix(self, **values: object) -> None:
        self.postfix = values
        self._maybe_report()

    def write(self, line: str) -> None:
        print(line, flush=True)

    def close(self) -> None:
        pass

    def line(self) -> str:
        """``[train] 12000/40000 (30%) updates=2000 r_dist=1.2 | 0:12:00 elapsed, ~0:28:00
        left``."""
        now = time.monotonic()
        elapsed = now - self.started
        since, n_then = self.recent[0]
        done = self.n - n_then
        left = (self.total - self.n) * (now - since) / done if done > 0 else float("nan")
        share = 100 * self.n / self.total if self.total else 100.0
        extra = " ".join(
            f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.postfix.items()
        )
        return (
            f"[{self.desc}] {self.n}/{self.total} ({share:.0f}%) {extra} | "
            f"{_clock(elapsed)} elapsed, ~{_clock(left)} left"
        )

    def _maybe_report(self) -> None:
        now = time.monotonic()
        if self.every_s > 0 and now - self.recent[-1][0] >= self.every_s:
            print(self.line(), flush=True)
            self.recent.append((now, self.n))


def _clock(seconds: float) -> str:
    if seconds != seconds:  # nan: nothing to estimate from yet
        return "?"
    seconds = int(seconds)
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def progress(
    total: int, desc: str, enabled: bool | None, initial: int = 0, every_s: float = 0.0
) -> tqdm | ProgressLines:
    """A tqdm bar where it is shown (``enabled``, or for ``None`` when stdout is a TTY), else
    :class:`ProgressLines` reporting every ``every_s`` seconds (never for 0)."""
    shown = sys.stdout.isatty() if enabled is None else enabled
    if not shown:
        return ProgressLines(total, desc, every_s, initial)
    return tqdm(total=total, initial=initial, desc=desc, dynamic_ncols=True, unit="step")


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
