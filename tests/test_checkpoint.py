"""Checkpoints: exact round trip (weights, optimizer, counters, RNG), atomic write, errors."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch
from torch import nn

from physdreamer.runs.checkpoint import load_checkpoint, save_checkpoint

META = {"agent": "physdreamer", "robot": "heron", "laser_beams": 256}


def make_parts(hidden: int = 8) -> tuple[dict[str, nn.Module], dict[str, torch.optim.Adam]]:
    model = nn.Sequential(nn.Linear(4, hidden), nn.Tanh(), nn.Linear(hidden, 1))
    head = nn.Linear(4, 2)
    modules = {"model": model, "head": head}
    optimizers = {name: torch.optim.Adam(m.parameters(), lr=1e-2) for name, m in modules.items()}
    return modules, optimizers


def update(modules, optimizers) -> float:
    """One noisy training step drawing from all three RNGs; returns the loss."""
    x = torch.randn(16, 4) + float(np.random.rand()) + random.random()
    loss = modules["model"](x).pow(2).mean() + modules["head"](x).pow(2).mean()
    for opt in optimizers.values():
        opt.zero_grad()
    loss.backward()
    for opt in optimizers.values():
        opt.step()
    return loss.item()


def test_round_trip_reproduces_the_next_updates(tmp_path):
    torch.manual_seed(0)
    modules, optimizers = make_parts()
    for _ in range(3):
        update(modules, optimizers)
    path = tmp_path / "ckpt.pt"
    save_checkpoint(
        path, modules=modules, optimizers=optimizers, counters={"updates": 3}, meta=META
    )
    expected_losses = [update(modules, optimizers) for _ in range(3)]
    expected_weights = {k: v.clone() for k, v in modules["model"].state_dict().items()}

    torch.manual_seed(123)  # a fresh process: other weights, other RNG state
    fresh_modules, fresh_optimizers = make_parts()
    restored = load_checkpoint(
        path, modules=fresh_modules, optimizers=fresh_optimizers, expected_meta=META
    )
    assert restored == {"counters": {"updates": 3}, "meta": META}
    assert fresh_optimizers["model"].state_dict()["state"][0]["step"] == 3
    losses = [update(fresh_modules, fresh_optimizers) for _ in range(3)]
    assert losses == expected_losses
    for key, value in fresh_modules["model"].state_dict().items():
        assert torch.equal(value, expected_weights[key]), key


def test_rng_restored_or_left_alone(tmp_path):
    modules, _ = make_parts()
    path = tmp_path / "ckpt.pt"
    save_checkpoint(path, modules=modules, optimizers=None, counters={}, meta=META)
    expected = (torch.rand(3), np.random.rand(), random.random())
    load_checkpoint(path, modules=modules)
    assert torch.equal(torch.rand(3), expected[0])
    assert np.random.rand() == expected[1]
    assert random.random() == expected[2]

    load_checkpoint(path, modules=modules)
    torch.rand(3)  # advance
    advanced = torch.get_rng_state()
    load_checkpoint(path, modules=modules, restore_rng=False)
    assert torch.equal(torch.get_rng_state(), advanced)


def test_failed_save_leaves_the_old_file_and_no_temp(tmp_path):
    modules, optimizers = make_parts()
    path = tmp_path / "ckpt.pt"
    save_checkpoint(path, modules=modules, optimizers=optimizers, counters={"n": 1}, meta=META)
    old_bytes = path.read_bytes()
    with pytest.raises(Exception, match="pickle|lambda"):
        save_checkpoint(
            path,
            modules=modules,
            optimizers=optimizers,
            counters={"n": 2},
            meta={**META, "bad": lambda: None},
        )
    assert path.read_bytes() == old_bytes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt.pt"]


def test_missing_file_is_named(tmp_path):
    modules, _ = make_parts()
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load_checkpoint(tmp_path / "nope.pt", modules=modules)


def test_meta_mismatch_names_key_and_values(tmp_path):
    modules, _ = make_parts()
    path = tmp_path / "ckpt.pt"
    save_checkpoint(path, modules=modules, optimizers=None, counters={}, meta=META)
    with pytest.raises(ValueError, match="checkpoint robot='heron' but run robot='husky'"):
        load_checkpoint(path, modules=modules, expected_meta={**META, "robot": "husky"})
    with pytest.raises(ValueError, match="has no 'seed'"):
        load_checkpoint(path, modules=modules, expected_meta={"seed": 0})


def test_shape_mismatch_names_parameter_and_shapes_and_changes_nothing(tmp_path):
    modules, optimizers = make_parts(hidden=8)
    path = tmp_path / "ckpt.pt"
    save_checkpoint(path, modules=modules, optimizers=optimizers, counters={}, meta=META)
    other, _ = make_parts(hidden=16)
    head_before = other["head"].weight.clone()
    with pytest.raises(ValueError, match=r"model\.0\.weight: checkpoint \(8, 4\), run \(16, 4\)"):
        load_checkpoint(path, modules=other)
    assert torch.equal(other["head"].weight, head_before)


def test_module_names_must_match(tmp_path):
    modules, _ = make_parts()
    path = tmp_path / "ckpt.pt"
    save_checkpoint(path, modules=modules, optimizers=None, counters={}, meta=META)
    with pytest.raises(ValueError, match=r"missing in checkpoint \['actor'\]"):
        load_checkpoint(path, modules={**modules, "actor": nn.Linear(2, 2)})
