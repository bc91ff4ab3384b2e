"""Replay: slices stay inside one episode, the folder round-trips, check_finite names the key,
mirrored slices are the left-right image."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from physdreamer.agent.losses import check_finite
from physdreamer.runs.replay import (
    make_replay,
    mirror_slices,
    recent_replay,
    reopen_replay,
    sample_slices,
    save_replay,
)

SLICE, BATCH = 50, 16


def episode_steps(
    episode: int, length: int, *, first_step: int = 0, ends: bool = True
) -> TensorDict:
    """``length`` steps of episode ``episode`` with the real keys and shapes (docs/design.md §5);
    ``episode``/``step`` are test-only markers. ``ends``: the last step ends the episode."""
    flag = torch.zeros(length, 1, dtype=torch.bool)
    last = flag.clone()
    last[-1] = ends
    step = torch.arange(first_step, first_step + length)
    return TensorDict(
        {
            "laser": torch.rand(length, 256) * 20,
            "proprio": torch.randn(length, 3),
            "action": torch.rand(length, 2) * 2 - 1,
            "is_init": (step == 0).unsqueeze(-1),
            "done": flag.clone(),
            "terminated": flag.clone(),
            "truncated": flag.clone(),
            "episode": torch.full((length,), episode),
            "step": step,
            "next": {
                "laser": torch.rand(length, 256) * 20,
                "proprio": torch.randn(length, 3),
                "reward": torch.randn(length, 1),
                "reward_distance": torch.randn(length, 1),
                "reward_velocity": torch.randn(length, 1),
                "done": last.clone(),
                "terminated": flag.clone(),
                "truncated": last.clone(),
            },
        },
        batch_size=[length],
    )


def assert_slices_within_episodes(batch: TensorDict) -> None:
    assert batch.shape == (BATCH, SLICE)
    episode, step = batch["episode"], batch["step"]
    assert (episode == episode[:, :1]).all(), "a slice crosses an episode boundary"
    assert (step.diff(dim=1) == 1).all(), "a slice skips or repeats steps"
    assert batch["is_init"][:, 0].all()
    assert not batch["is_init"][:, 1:].any()
    assert batch["next", "truncated"][:, -1].all()  # TorchRL marks every slice end


def test_slices_never_cross_episodes(tmp_path):
    rb = make_replay(tmp_path / "replay", capacity=2000, slice_len=SLICE, batch_size=BATCH)
    lengths = [120, 30, 200, 51, 77, 49, 300]  # 30 and 49 are too short to be sampled
    for episode, length in enumerate(lengths):
        rb.extend(episode_steps(episode, length))
    seen = set()
    for _ in range(30):
        batch = sample_slices(rb)
        assert_slices_within_episodes(batch)
        seen.update(batch["episode"][:, 0].tolist())
    assert seen == {0, 2, 3, 4, 6}


def test_slices_respect_the_cursor_of_a_full_buffer(tmp_path):
    rb = make_replay(tmp_path / "replay", capacity=300, slice_len=SLICE, batch_size=BATCH)
    for episode, length in enumerate([150, 150, 110]):  # the third overwrites the first
        rb.extend(episode_steps(episode, length))
    assert len(rb) == 300
    for _ in range(30):
        assert_slices_within_episodes(sample_slices(rb))


def test_recent_slices_come_from_the_newest_episodes_only(tmp_path):
    rb = make_replay(tmp_path / "replay", capacity=5000, slice_len=SLICE, batch_size=BATCH)
    for episode in range(6):
        rb.extend(episode_steps(episode, 200))
    recent = recent_replay(rb, 400, slices=BATCH)
    seen = set()
    for _ in range(30):
        batch = sample_slices(recent)
        assert_slices_within_episodes(batch)
        seen.update(batch["episode"][:, 0].tolist())
    assert seen == {4, 5}  # the newest 400 steps, both sampled


def test_recent_slices_follow_the_cursor_of_a_full_buffer(tmp_path):
    rb = make_replay(tmp_path / "replay", capacity=300, slice_len=SLICE, batch_size=BATCH)
    for episode, length in enumerate([150, 150, 100]):  # the third overwrites 100 rows
        rb.extend(episode_steps(episode, length))
    recent = recent_replay(rb, 250, slices=BATCH)  # episode 1, then all of episode 2
    episodes = set()
    for _ in range(30):
        batch = sample_slices(recent)
        assert_slices_within_episodes(batch)
        episodes.update(batch["episode"][:, 0].tolist())
    assert episodes == {1, 2}
    with pytest.raises(ValueError, match="recent steps"):
        recent_replay(rb, 301, slices=1)


def test_make_replay_refuses_a_folder_with_a_replay(tmp_path):
    rb = make_replay(tmp_path, capacity=500)
    rb.extend(episode_steps(0, 100))
    with pytest.raises(FileExistsError, match="reopen_replay"):
        make_replay(tmp_path, capacity=500)


def test_reopen_without_save_fails(tmp_path):
    with pytest.raises(FileNotFoundError, match="save_replay"):
        reopen_replay(tmp_path, capacity=500)


@pytest.mark.parametrize("prefetch", [None, 2])
def test_round_trip_through_the_folder(tmp_path, prefetch):
    folder = tmp_path / "replay"
    opts = dict(capacity=1000, slice_len=SLICE, batch_size=BATCH, prefetch=prefetch)
    rb = make_replay(folder, **opts)
    rb.extend(episode_steps(0, 200))
    rb.extend(episode_steps(1, 80, ends=False))  # a run killed mid-episode
    assert save_replay(rb) == folder
    before = rb.storage[:280].clone()
    del rb

    reopened = reopen_replay(folder, **opts)
    assert len(reopened) == 280
    stored = reopened.storage[:280]
    for key in ("laser", "proprio", "action", ("next", "reward"), "episode"):
        assert torch.equal(stored[key], before[key]), key
    assert stored["next", "truncated"][-1].item(), "the interrupted episode must end"
    assert_slices_within_episodes(sample_slices(reopened))

    reopened.extend(episode_steps(2, 120))  # new episode after the restart
    assert len(reopened) == 400
    assert torch.equal(reopened.storage[:280]["laser"], before["laser"]), "data overwritten"
    assert torch.equal(reopened.storage[280:400]["episode"], torch.full((120,), 2))
    for _ in range(30):
        assert_slices_within_episodes(sample_slices(reopened))

    save_replay(reopened)
    again = reopen_replay(folder, **opts)
    assert len(again) == 400
    assert torch.equal(again.storage[280:400]["episode"], torch.full((120,), 2))


def test_reopen_with_another_capacity_fails(tmp_path):
    rb = make_replay(tmp_path, capacity=500)
    rb.extend(episode_steps(0, 100))
    save_replay(rb)
    with pytest.raises(ValueError, match="capacity 500"):
        reopen_replay(tmp_path, capacity=600)


def test_check_finite_names_the_key():
    batch = episode_steps(0, 60)
    check_finite(batch)
    batch["next", "reward"][7] = float("nan")
    with pytest.raises(ValueError, match=r"'next', 'reward'.*1 NaN, 0 inf"):
        check_finite(batch)
    batch = episode_steps(0, 60)
    batch["laser"][3, 5] = float("inf")
    with pytest.raises(ValueError, match=r"'laser'.*0 NaN, 1 inf"):
        check_finite(batch)


def saved_twice(folder) -> None:
    """A replay in ``folder`` saved after 200 steps, then after 300."""
    rb = make_replay(folder, capacity=1000, slice_len=SLICE, batch_size=BATCH)
    rb.extend(episode_steps(0, 200))
    save_replay(rb)
    rb.extend(episode_steps(1, 100))
    save_replay(rb)


@pytest.mark.parametrize("torn", ["writer/metadata.json", "storage/storage_metadata.json",
                                  "storage/meta.json", "prefetch.pkl"])
def test_a_save_torn_by_a_kill_gives_way_to_the_one_before(tmp_path, torn):
    folder = tmp_path / "replay"
    saved_twice(folder)
    (folder / torn).write_bytes((folder / torn).read_bytes()[:7])  # killed mid-write

    reopened = reopen_replay(folder, capacity=1000, slice_len=SLICE, batch_size=BATCH)
    assert len(reopened) == reopened.write_count == 200, "not the save before the torn one"
    assert reopened.storage[:200]["episode"].eq(0).all()
    assert reopened.storage[199]["next", "truncated"].item()
    again = reopen_replay(folder, capacity=1000, slice_len=SLICE, batch_size=BATCH)
    assert len(again) == 200, "the earlier save was not restored in place"


def test_a_save_ahead_of_the_checkpoint_gives_way_to_the_one_it_saw(tmp_path):
    """A kill between the replay's save and the checkpoint's: the checkpoint saw 200 writes."""
    folder = tmp_path / "replay"
    saved_twice(folder)
    assert len(reopen_replay(folder, 1000, SLICE, BATCH, writes=300)) == 300
    assert len(reopen_replay(folder, 1000, SLICE, BATCH, writes=200)) == 200
    with pytest.raises(ValueError, match="neither its last save .* holds 200 writes, the "
                       "checkpoint 300.*resume_fresh=true"):
        reopen_replay(folder, 1000, SLICE, BATCH, writes=300)  # 300 is gone now


def test_a_torn_first_save_is_refused_naming_the_way_out(tmp_path):
    folder = tmp_path / "replay"
    rb = make_replay(folder, capacity=1000, slice_len=SLICE, batch_size=BATCH)
    rb.extend(episode_steps(0, 200))
    save_replay(rb)
    (folder / "writer" / "metadata.json").write_text("{")
    with pytest.raises(ValueError, match="no previous save is kept; start over with resume_fresh"):
        reopen_replay(folder, capacity=1000, slice_len=SLICE, batch_size=BATCH)


def _slices(batch: int = 6, steps: int = 4) -> TensorDict:
    torch.manual_seed(0)
    step = {"laser": torch.rand(batch, steps, 8), "proprio": torch.randn(batch, steps, 3),
            "pose": torch.randn(batch, steps, 3), "action": torch.rand(batch, steps, 2) * 2 - 1}
    nxt = {k: torch.randn_like(v) for k, v in step.items() if k != "action"}
    return TensorDict({**step, "next": {**nxt, "reward": torch.randn(batch, steps, 1)}},
                      batch_size=[batch, steps])


def test_mirrored_slices_are_the_left_right_image_and_mirroring_twice_restores_them():
    batch = _slices()
    assert mirror_slices(batch, "heron", 0.0) is batch
    image = mirror_slices(batch, "heron", 1.0)
    torch.testing.assert_close(image["laser"], batch["laser"].flip(-1))
    torch.testing.assert_close(image["next", "proprio"],
                               batch["next", "proprio"] * torch.tensor([1.0, -1.0, -1.0]))
    torch.testing.assert_close(image["action"], batch["action"].flip(-1))  # thrusters swap
    torch.testing.assert_close(image["next", "reward"], batch["next", "reward"])
    torch.testing.assert_close(mirror_slices(image, "heron", 1.0)["pose"], batch["pose"])
    husky = mirror_slices(batch, "husky", 1.0)["action"]
    torch.testing.assert_close(husky, batch["action"] * torch.tensor([1.0, -1.0]))  # turn flips
    torch.manual_seed(1)
    half = mirror_slices(batch, "heron", 0.5)
    flipped = (half["laser"] != batch["laser"]).flatten(1).any(-1)
    assert 0 < flipped.sum() < len(flipped)  # whole slices, some of them
    assert ((half["laser"] != batch["laser"]).flatten(1).all(-1) == flipped).all()
