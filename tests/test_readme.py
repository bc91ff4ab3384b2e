"""The README's "Common commands": each composes and validates as written (placeholders
aside), and each runs to completion at smoke size (``pytest -m slow``)."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest
from conftest import ROOT, compose_cfg, launch, ok

from physdreamer.config import validate

PLACEHOLDERS = ("<run folder>", "<Heron run folder>", "<folder>")


def readme_commands() -> list[str]:
    """What follows ``python launch.py`` on each line of the README's command block."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## Common commands", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    prefix = "python launch.py"
    lines = (line.split("  #", 1)[0].strip() for line in block.splitlines())
    return [line[len(prefix):].strip() for line in lines if line.startswith(prefix)]


def _arguments(command: str, **folders: Path) -> list[str]:
    """``command`` split into arguments, its placeholders replaced by ``folders``: ``dynamics``
    (a folder holding ``dynamics.pt``), ``run`` (a run folder), ``root`` (a folder of runs)."""
    command = command.replace("<run folder>/dynamics.pt", str(folders["dynamics"] / "dynamics.pt"))
    for placeholder in ("<run folder>", "<Heron run folder>"):
        command = command.replace(placeholder, str(folders["run"]))
    return shlex.split(command.replace("<folder>", str(folders["root"])))


def test_the_readme_shows_the_commands_a_user_needs():
    joined = readme_commands()
    assert len(joined) >= 12
    for needed in ("mode=eval", "mode=report", "mode=transfer", "mode=pretrain_dynamics",
                   "resume=", "experiment=demonstrations", "agent=dreamer", "--help", "-m"):
        assert any(needed in command for command in joined), needed


@pytest.mark.parametrize("command", readme_commands())
def test_each_readme_command_composes_and_validates(command: str, tmp_path: Path):
    if command == "--help":
        assert "mode" in ok(launch("--help")).stdout
        return
    args = _arguments(command, dynamics=tmp_path, run=tmp_path, root=tmp_path)
    cfg = compose_cfg(*(a.split(",")[0] for a in args if a != "-m"))  # a sweep: its first member
    if not any(p in command for p in PLACEHOLDERS):  # those name folders this test does not make
        validate(cfg)


def _at_smoke_size(args: list[str]) -> list[str]:
    """``args`` on the smoke preset: ``experiment=X`` becomes ``experiment=[X,smoke]``."""
    out, preset = [], False
    for arg in args:
        if arg.startswith("experiment="):
            arg, preset = f"experiment=[{arg.split('=', 1)[1]},smoke]", True
        out.append(arg)
    return out if preset else [*out, "experiment=smoke"]


@pytest.mark.slow
def test_each_readme_command_runs_at_smoke_size(tmp_path: Path):
    source = tmp_path / "runs" / "source"
    ok(launch("experiment=smoke", f"hydra.run.dir={source}", timeout=900))
    pretrained = source
    for i, command in enumerate(readme_commands()):
        if command == "--help":
            ok(launch("--help"))
            continue
        args = _at_smoke_size(
            _arguments(command, dynamics=pretrained, run=source, root=tmp_path / "runs")
        )
        folder = tmp_path / "runs" / f"c{i}"
        where = [f"hydra.sweep.dir={folder}" if "-m" in args else f"hydra.run.dir={folder}"]
        if any(a.startswith("resume=") for a in args):
            where = []
        result = launch(*args, *where, timeout=900)
        assert result.returncode == 0, (command, result.stdout[-2000:], result.stderr[-2000:])
        if "mode=pretrain_dynamics" in command:
            pretrained = folder
