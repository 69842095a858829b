"""Checkpoint round trip through the factories: the restored run equals the saved one."""

import torch
from hydra import compose, initialize_config_dir

from torchrl_mega.training import (
    OptimizationSchedule,
    RunProgress,
    find_checkpoint,
    load_checkpoint,
    restore_training_state,
    save_checkpoint,
    training_state,
)

from .conftest import CONF, build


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
    schedule.steps_for(3, len(replay))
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
