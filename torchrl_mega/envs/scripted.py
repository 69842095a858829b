"""Hand-written controllers for the Fetch tasks, used as sanity checks that the tasks are solvable.

The policies are stateless: every decision (approach, descend, grasp, carry, place, release) is read
off the current observation, so one function serves any number of envs and episodes without reset.
Actions follow the Fetch convention: ``[dx, dy, dz, finger]`` in ``[-1, 1]``, where a unit
displacement asks the mocap for 5 cm and ``finger`` > 0 opens, < 0 closes the gripper.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

__all__ = ["pick_and_place_policy", "rollout", "stack2_policy"]

# Proportional gain on position errors (metres -> action units); an error of 1 / GAIN saturates the
# action. The mocap weld lets the gripper cover roughly two thirds of the commanded step, so 20
# closes most of an error in one step without overshoot.
GAIN = 20.0
OPEN, CLOSE = 1.0, -1.0
# Finger joint sum (two slides, 0 to 0.05 each) is about 0.1 open and 0.048 clamped on a 5 cm block.
_WIDTH_HELD = (0.03, 0.07)
_HOLD_TOL = 0.03  # block centre this close to the gripper centre (and fingers clamped): held
_DESCEND_TOL = 0.0075  # close the fingers once the gripper is this close to the block's centre height
_ALIGN_TOL = 0.012  # x-y error small enough to descend onto a block or a place target
_HOVER = 0.05  # approach height above a block's centre before descending
_CLEARANCE = 0.03  # carry height above a place target on the table / on the bottom block
# Release once the carried block is this close to its target: the bottom block may drop a little
# onto the table, the top one is set down gently on the stack.
_RELEASE_TOL_BOTTOM = 0.02
_RELEASE_TOL_TOP = 0.01
_PLACED_TOL = 0.02  # a released block this close to its target counts as placed


def _move(target: np.ndarray, grip: np.ndarray, finger: float) -> np.ndarray:
    delta = np.clip(GAIN * (target - grip), -1.0, 1.0)
    return np.concatenate([delta, [finger]]).astype(np.float32)


def _holding(grip: np.ndarray, width: float, block: np.ndarray) -> bool:
    return bool(np.linalg.norm(block - grip) < _HOLD_TOL and _WIDTH_HELD[0] < width < _WIDTH_HELD[1])


def _approach_and_grasp(grip: np.ndarray, block: np.ndarray) -> np.ndarray:
    """Open, move above ``block``, descend and close; assumes the block is not yet held."""
    rel = block - grip
    xy_err = np.linalg.norm(rel[:2])
    if xy_err > _ALIGN_TOL:
        # Stay above the block's top while travelling so that no block is swept off the table;
        # the height target drops as the gripper closes in, which saves a step per grasp.
        hover = block + np.array([0.0, 0.0, _HOVER * min(1.0, xy_err / 0.03)])
        if grip[2] < block[2] + _HOVER / 2 and xy_err > 0.03:
            hover[:2] = grip[:2]  # low beside a block (just released one): rise before moving
        return _move(hover, grip, OPEN)
    if rel[2] < -_DESCEND_TOL:
        return _move(block, grip, OPEN)
    return _move(block, grip, CLOSE)


def _carry(grip: np.ndarray, block: np.ndarray, target: np.ndarray, clearance: float) -> np.ndarray:
    """Carry a held block to ``target``; with ``clearance`` > 0 come down on it from above."""
    # Drive the block, not the gripper, onto the target: the grasp need not be centred.
    offset = grip - block
    xy_err = np.linalg.norm((target - block)[:2])
    waypoint = target.copy()
    if clearance > 0 and xy_err > _ALIGN_TOL:
        waypoint[2] = target[2] + clearance * min(1.0, xy_err / 0.03)
        if block[2] < target[2] + clearance / 2 and xy_err > 0.03:
            waypoint[:2] = block[:2]  # rise clear of the other block before travelling
    return _move(waypoint + offset, grip, CLOSE)


def pick_and_place_policy(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Grasp the block and hold it at the desired goal (FetchPickAndPlace and its Hard/Height variants).

    Args:
        obs: a Fetch PickAndPlace observation dict (``observation`` of 25 values, ``desired_goal``).

    Returns:
        A float32 action of shape ``(4,)``.

    Example:
        >>> import gymnasium as gym
        >>> import torchrl_mega.envs  # registers the ids
        >>> env = gym.make("torchrl_mega/FetchPickAndPlaceHard-v0")
        >>> obs, _ = env.reset(seed=0)
        >>> pick_and_place_policy(obs).shape
        (4,)
    """
    o = obs["observation"]
    grip, block, width = o[0:3], o[3:6], float(o[9] + o[10])
    if _holding(grip, width, block):
        return _carry(grip, block, np.asarray(obs["desired_goal"], dtype=np.float64), clearance=0.0)
    return _approach_and_grasp(grip, block)


def _release(grip: np.ndarray) -> np.ndarray:
    # Open in place: moving away while the fingers open would drag the block off its target.
    return _move(grip, grip, OPEN)


def stack2_policy(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Stack ``object0`` on its target, then ``object1`` on top of it, release and retreat (FetchStack2).

    The top block is placed on the bottom block's *actual* position (plus one block height), so a
    small placing error of the bottom block does not topple the stack.

    Args:
        obs: a FetchStack2 observation dict (``observation`` of 40 values, ``desired_goal`` of 6).

    Returns:
        A float32 action of shape ``(4,)``.

    Example:
        >>> import gymnasium as gym
        >>> import torchrl_mega.envs  # registers the ids
        >>> env = gym.make("torchrl_mega/FetchStack2-v0")
        >>> obs, _ = env.reset(seed=0)
        >>> stack2_policy(obs).shape
        (4,)
    """
    o = obs["observation"]
    goal = np.asarray(obs["desired_goal"], dtype=np.float64)
    grip, width = o[0:3], float(o[3] + o[4])
    bottom, top = o[10:13], o[25:28]
    size = goal[5] - goal[2]  # block edge: the top target is one block above the bottom one
    bottom_err = np.linalg.norm(bottom - goal[0:3])

    if _holding(grip, width, bottom):
        if bottom_err < _RELEASE_TOL_BOTTOM:
            return _release(grip)
        return _carry(grip, bottom, goal[0:3], clearance=_CLEARANCE)
    if bottom_err >= _PLACED_TOL:
        if _holding(grip, width, top):  # holding the wrong block (the bottom one was knocked): drop it
            return _release(grip)
        return _approach_and_grasp(grip, bottom)

    top_target = bottom + np.array([0.0, 0.0, size])
    top_err = np.linalg.norm(top - top_target)
    if _holding(grip, width, top):
        if top_err < _RELEASE_TOL_TOP:
            return _release(grip)
        return _carry(grip, top, top_target, clearance=_CLEARANCE)
    if top_err < _PLACED_TOL:  # done: keep the fingers open and back off above the stack
        return _move(top_target + np.array([0.0, 0.0, 0.1]), grip, OPEN)
    return _approach_and_grasp(grip, top)


def rollout(
    env: gym.Env, policy: Callable[[dict[str, np.ndarray]], np.ndarray], seed: int | None = None
) -> tuple[bool, int]:
    """Run one episode of ``policy`` until the env truncates or terminates.

    Args:
        env: a goal env made with a time limit (e.g. through ``gymnasium.make``).
        policy: maps an observation dict to an action.
        seed: passed to ``env.reset``.

    Returns:
        ``(success of the last step, number of steps)``: the paper's evaluation rule.

    Example:
        >>> import gymnasium as gym
        >>> import torchrl_mega.envs  # registers the ids
        >>> env = gym.make("torchrl_mega/FetchPickAndPlaceHard-v0")
        >>> rollout(env, pick_and_place_policy, seed=0)
        (True, 50)
    """
    obs, _ = env.reset(seed=seed)
    steps, success = 0, False
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        steps += 1
        success = bool(info["is_success"])
        if terminated or truncated:
            return success, steps
