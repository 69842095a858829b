"""Checkpoints: the restored run equals the saved one, and damage, a full disk or the old layout never
cost the last good checkpoint (issue 13)."""

import os
import shutil
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tests.forked import run_script
from torchrl_mega.replay import RFAABWriter
from torchrl_mega.training import (
    EpisodeStats,
    MetricMeans,
    MissingCheckpointError,
    OptimizationSchedule,
    RunProgress,
    find_checkpoint,
    load_checkpoint,
    restore_training_state,
    save_checkpoint,
    training_state,
)
from torchrl_mega.training import checkpoint as ckpt
from torchrl_mega.training.checkpoint import rng_state

from .conftest import CONF, build

ROOT = Path(__file__).resolve().parents[2]


def test_save_and_restore_everything(tmp_path):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(
            "config",
            overrides=[
                "env=pointmaze",
                "selector=mega",
                "agent.hidden=[16]",
                "train.batch_size=32",
                "train.buffer_size=2000",
                "train.eval_envs=2",
            ],
        )
    _, env, agent, replay, selector = build(cfg)
    # one env's 3 full episodes and half of a fourth: the half stays pending in the writer
    data = env.rollout(175, break_when_any_done=False)
    replay.extend(data)
    agent.normalizer.update(torch.cat([data["observation"], data["desired_goal"]], -1).flatten(0, -2))
    for step in range(1, 4):
        agent.update(replay.sample())
        selector.optimization_step(step)
    schedule = OptimizationSchedule(2, min_buffer=0)
    schedule.calls_for(3)
    progress = RunProgress.every(5000, 1000, 0)
    progress.env_steps, progress.optim_steps = 350, 3
    stateful = {"agent": agent, "selector": selector, "schedule": schedule, "progress": progress}
    save_checkpoint(tmp_path, training_state({"note": "x"}, **stateful), replay)

    _, env2, agent2, replay2, selector2 = build(cfg)
    schedule2, progress2 = OptimizationSchedule(2, min_buffer=0), RunProgress()
    state = load_checkpoint(find_checkpoint(tmp_path), replay2)
    restore_training_state(state, agent=agent2, selector=selector2, schedule=schedule2, progress=progress2)
    assert progress2.env_steps == 350 and progress2.optim_steps == 3
    assert progress2.eval_cadence.next_at == 5000 and schedule2.state_dict() == schedule.state_dict()
    assert (
        len(replay2) == len(replay)
        and replay2.writer.pending_transitions == replay.writer.pending_transitions
    )
    assert torch.equal(replay2[:]["next", "achieved_goal"], replay[:]["next", "achieved_goal"])
    for (k, a), (_, b) in zip(
        agent.state_dict()["modules"].items(), agent2.state_dict()["modules"].items(), strict=True
    ):
        if isinstance(a, torch.Tensor):
            assert torch.equal(a, b), k
    assert torch.equal(agent2.normalizer.mean, agent.normalizer.mean)
    assert selector2.state_dict().keys() == selector.state_dict().keys()
    for k, v in selector.state_dict().items():
        if isinstance(v, torch.Tensor):
            torch.testing.assert_close(v, selector2.state_dict()[k], rtol=0, atol=0, equal_nan=True, msg=k)
    obs, goal = data["observation"][0, :4], data["desired_goal"][0, :4]
    assert torch.equal(agent.q_value(obs, goal), agent2.q_value(obs, goal))


# -- the checkpoint files themselves, with a tiny replay buffer (issue 13) --------------------------------
def tiny_replay(capacity: int = 60) -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(storage=LazyTensorStorage(capacity), writer=RFAABWriter(), batch_size=4)


def replay_at(step: int, capacity: int = 60) -> TensorDictReplayBuffer:
    """The replay after steps 1..step, each two envs' 5 transitions (observations ``step + t``): env 0's
    episode ends at its last one, env 1's at t = 2, so that env 1 always leaves 2 transitions pending."""
    replay = tiny_replay(capacity)
    for k in range(1, step + 1):
        done = torch.zeros(2, 5, 1, dtype=torch.bool)
        done[0, 4] = done[1, 2] = True
        is_init = torch.zeros(2, 5, 1, dtype=torch.bool)  # episode starts, as InitTracker marks them
        is_init[0, 0] = is_init[1, 3] = True
        is_init[1, 0] = k == 1
        obs = (k + torch.arange(5.0))[None, :, None].expand(2, 5, 3)
        replay.extend(TensorDict({"observation": obs, "is_init": is_init, ("next", "done"): done}, [2, 5]))
    return replay


def contents(replay: TensorDictReplayBuffer) -> tuple[int, int, list]:
    return len(replay), replay.writer.pending_transitions, replay[:]["observation"].tolist()


def save_step(run_dir: Path, step: int, with_replay: bool = True) -> Path:
    state = {"step": step, "weights": torch.full((3,), float(step))}
    return save_checkpoint(run_dir, state, replay_at(step) if with_replay else None)


def loaded(run_dir: Path) -> tuple[int, tuple]:
    """``(step, replay contents)`` of the checkpoint a resume of ``run_dir`` uses."""
    replay = tiny_replay()
    state = load_checkpoint(find_checkpoint(run_dir), replay)
    assert torch.equal(state["weights"], torch.full((3,), float(state["step"])))
    return state["step"], contents(replay)


def one_line(err: pytest.ExceptionInfo) -> str:
    message = str(err.value)
    assert "\n" not in message and "Traceback" not in message
    return message


def memmap(checkpoint: Path) -> Path:
    return checkpoint / "replay" / "storage" / "observation.memmap"


def test_saves_keep_the_newest_two_and_point_the_old_path_at_the_newest(tmp_path):
    for step in range(1, 5):
        newest = save_step(tmp_path, step)
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["000005", "000006"]
    assert newest == tmp_path / "checkpoints" / "000006"
    # readers of the old layout's path (plots, scripts) see the newest checkpoint
    assert (tmp_path / "checkpoint").resolve() == newest.resolve()
    assert torch.load(tmp_path / "checkpoint" / "state.pt", weights_only=False)["step"] == 4
    assert loaded(tmp_path) == (4, contents(replay_at(4)))


def test_truncated_replay_file_falls_back_on_the_previous_checkpoint(tmp_path, caplog):
    # issue 13.2: a truncated memmap loaded silently as zeros
    save_step(tmp_path, 1)
    newest = save_step(tmp_path, 2)
    data = memmap(newest).read_bytes()
    memmap(newest).write_bytes(data[: len(data) // 3])
    assert loaded(tmp_path) == (1, contents(replay_at(1)))
    assert "observation.memmap has" in caplog.text and "using the older checkpoint" in caplog.text


def test_damaged_only_checkpoint_is_a_one_line_error(tmp_path):
    newest = save_step(tmp_path, 1)
    data = bytearray(memmap(newest).read_bytes())
    data[7] ^= 0x10  # one flipped bit: the size is right, the checksum is not
    memmap(newest).write_bytes(bytes(data))
    with pytest.raises(MissingCheckpointError) as err:
        loaded(tmp_path)
    assert "observation.memmap does not match its checksum" in one_line(err)
    with pytest.raises(MissingCheckpointError) as err:  # a path given directly is checked as well
        load_checkpoint(newest, tiny_replay())
    assert "damaged" in one_line(err)


@pytest.mark.parametrize("damage", ["truncate", "delete"])
def test_truncated_or_missing_state_falls_back_on_the_previous_checkpoint(tmp_path, damage):
    # issue 13.10
    save_step(tmp_path, 1)
    state = save_step(tmp_path, 2) / "state.pt"
    if damage == "truncate":
        state.write_bytes(state.read_bytes()[:100])
    else:
        state.unlink()
    assert loaded(tmp_path)[0] == 1


@pytest.mark.parametrize("damage", ["truncate", "delete"])
def test_resume_from_a_damaged_state_is_one_line(tmp_path, damage):
    # issue 13.10: train.py resume= printed torch.load's traceback
    run_dir = tmp_path / "run"
    save_step(run_dir, 1)
    state = find_checkpoint(run_dir) / "state.pt"
    if damage == "truncate":
        state.write_bytes(state.read_bytes()[:100])
    else:
        state.unlink()
    proc = run_script(
        ROOT / "train.py",
        [f"resume={run_dir}", "torch_threads=1"],
        cwd=tmp_path,
        timeout=240,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert proc.returncode == 2 and len(errors) == 1, proc.stderr[-2000:]
    assert "state.pt" in errors[0] and "Traceback" not in proc.stderr


def test_no_room_for_a_checkpoint_is_a_one_line_error_that_keeps_the_previous(tmp_path, monkeypatch):
    # issue 13.8: a full disk ended the replay dump with SIGBUS, leaving a partial checkpoint
    save_step(tmp_path, 1)
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(shutil, "disk_usage", lambda _: usage._replace(free=100_000))
    with pytest.raises(MissingCheckpointError) as err:
        save_step(tmp_path, 2)
    message = one_line(err)
    assert "free some space" in message and "000003 is kept" in message
    assert [p.name for p in (tmp_path / "checkpoints").iterdir()] == ["000003"]
    assert loaded(tmp_path)[0] == 1


def test_short_of_room_the_older_fallback_goes_first(tmp_path, monkeypatch, caplog):
    save_step(tmp_path, 1)
    save_step(tmp_path, 2)
    older, real = tmp_path / "checkpoints" / "000003", shutil.disk_usage
    # room for the new checkpoint only once the older fallback (big, as far as the check knows) is gone
    monkeypatch.setattr(
        shutil, "disk_usage", lambda p: real(p)._replace(free=0) if older.exists() else real(p)
    )
    monkeypatch.setattr(ckpt, "_disk_size", lambda p: real(p).free)
    save_step(tmp_path, 3)
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["000004", "000005"]
    assert "removing the older checkpoint 000003 to make room" in caplog.text
    assert loaded(tmp_path)[0] == 3


# -- run directories of the layout before issue 13: checkpoint/, checkpoint.old/, checkpoint.tmp/ ----------
def legacy_save(run_dir: Path, name: str, step: int, complete: bool = True) -> None:
    """What the old save_checkpoint left under ``run_dir/name``."""
    path = run_dir / name
    path.mkdir(parents=True)
    torch.save(
        {"step": step, "weights": torch.full((3,), float(step)), "rng": rng_state()}, path / "state.pt"
    )
    replay_at(step).dumps(path / "replay")
    if complete:
        (path / "COMPLETE").touch()


def test_old_layout_resumes_and_moves_into_numbered_checkpoints(tmp_path):
    legacy_save(tmp_path, "checkpoint", 1)
    assert loaded(tmp_path) == (1, contents(replay_at(1)))
    save_step(tmp_path, 2)
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["000001", "000002"]
    assert (tmp_path / "checkpoint").is_symlink() and loaded(tmp_path)[0] == 2


def test_old_layout_cut_between_its_two_renames_resumes_from_the_complete_tmp(tmp_path):
    # issue 13.1: a kill between the old swap's renames left checkpoint.old and a complete checkpoint.tmp,
    # and the next save deleted .old before renaming .tmp
    legacy_save(tmp_path, "checkpoint.old", 1)
    legacy_save(tmp_path, "checkpoint.tmp", 2)
    assert loaded(tmp_path)[0] == 2
    save_step(tmp_path, 3)
    assert loaded(tmp_path)[0] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint", "checkpoints"]


def test_old_layout_incomplete_tmp_is_ignored_and_removed(tmp_path):
    legacy_save(tmp_path, "checkpoint", 1)
    legacy_save(tmp_path, "checkpoint.tmp", 2, complete=False)
    assert loaded(tmp_path)[0] == 1
    save_step(tmp_path, 3)
    assert not (tmp_path / "checkpoint.tmp").exists() and loaded(tmp_path)[0] == 3


def test_old_layout_truncated_state_is_a_one_line_error(tmp_path):
    legacy_save(tmp_path, "checkpoint", 1)
    state = tmp_path / "checkpoint" / "state.pt"
    state.write_bytes(state.read_bytes()[:-200])
    with pytest.raises(MissingCheckpointError) as err:
        find_checkpoint(tmp_path)
    assert "state.pt cannot be read" in one_line(err)


def test_a_checkpoint_saved_before_the_episode_and_loss_windows_restores_them_empty():
    progress, episodes, losses = RunProgress(env_steps=400), EpisodeStats(), MetricMeans()
    restore_training_state(
        {"progress": progress.state_dict()}, progress=progress, episodes=episodes, losses=losses
    )
    assert progress.env_steps == 400 and episodes.flush(400).keys() == {"env_steps_per_s", "torch_threads"}
    assert losses.flush() == {}
    with pytest.raises(KeyError):  # anything else a checkpoint must hold is still required
        restore_training_state({}, progress=progress)


def test_a_replay_with_only_unfinished_episodes_is_saved(tmp_path):
    # issue 27.17: before the first episodes end the storage is empty; the checkpoint held nothing of them
    replay = tiny_replay()
    done = torch.zeros(2, 5, 1, dtype=torch.bool)
    is_init = torch.zeros(2, 5, 1, dtype=torch.bool)
    is_init[:, 0] = True  # (as InitTracker marks episode starts)
    batch = {"observation": torch.ones(2, 5, 3), "is_init": is_init, ("next", "done"): done}
    replay.extend(TensorDict(batch, [2, 5]))
    save_checkpoint(tmp_path, {"step": 1}, replay)
    restored = tiny_replay()
    load_checkpoint(find_checkpoint(tmp_path), restored)
    assert len(restored) == 0 and restored.writer.pending_lengths == [5, 5]
    restored.writer.end_pending_episodes()
    assert len(restored) == 10 and restored[:]["observation"].eq(1).all()
