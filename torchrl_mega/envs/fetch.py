"""Fetch goal envs of the paper: FetchPickAndPlace with goals at a chosen height, and FetchStack2.

Both build on gymnasium-robotics' MuJoCo Fetch classes (``MujocoFetchEnv``), so the arm, its mocap
control (4-D action: gripper displacement of up to 5 cm per step in x, y, z and a finger command), the
20 physics substeps per step and the sparse -1 / 0 reward convention are the library's.

* :class:`FetchPickAndPlaceHeightEnv` is ``FetchPickAndPlace-v4`` with only the goal height changed:
  every desired goal is ``height_offset + U(low, high)`` above the table (``height_offset`` is the
  block's resting height), instead of the original's 50 % on the table and 50 % at ``U(0, 0.45)``.
  ``torchrl_mega/FetchPickAndPlaceHard-v0`` uses ``(0.2, 0.45)`` (appendix C.1), and
  ``torchrl_mega/FetchPickAndPlaceHeight-v0`` takes any ``height_range`` (appendix D.2).
* :class:`FetchStack2Env` has two 5 cm blocks that must both be moved into a two-block stack.

Neither env terminates: episodes end by the registered 50-step time limit only.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium_robotics
import mujoco
import numpy as np
from gymnasium.utils.ezpickle import EzPickle
from gymnasium_robotics.envs.fetch import MujocoFetchEnv
from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv
from gymnasium_robotics.envs.robot_env import MujocoRobotEnv
from gymnasium_robotics.utils import rotations

__all__ = [
    "FETCH_ASSET_DIR",
    "STACK2_XML",
    "FetchPickAndPlaceHeightEnv",
    "FetchStack2Env",
    "resolve_fetch_model",
]

#: gymnasium-robotics' Fetch asset folder (robot.xml, shared.xml; meshes and textures one level up).
FETCH_ASSET_DIR = Path(gymnasium_robotics.__file__).resolve().parent / "envs" / "assets" / "fetch"
#: Our Stack2 model, written with paths relative to :data:`FETCH_ASSET_DIR`.
STACK2_XML = Path(__file__).resolve().parent / "assets" / "fetch_stack2.xml"


def resolve_fetch_model(xml_path: str | os.PathLike, cache_dir: str | os.PathLike | None = None) -> str:
    """Write a loadable copy of a Fetch model whose paths are relative to gymnasium-robotics' assets.

    MuJoCo resolves ``<include file=...>``, ``meshdir`` and ``texturedir`` against the folder of the
    model file, so a model living in this package cannot point at the installed gymnasium-robotics
    with relative paths. This rewrites those attributes into absolute paths under
    :data:`FETCH_ASSET_DIR` and stores the result in a cache file named by its content hash (written
    atomically, so parallel env workers can share it).

    Args:
        xml_path: MJCF file whose compiler dirs and includes are relative to :data:`FETCH_ASSET_DIR`.
        cache_dir: where to write the resolved copy; default ``<tmp>/torchrl_mega_models``.

    Returns:
        Absolute path of the resolved model file.

    Example:
        >>> import mujoco
        >>> path = resolve_fetch_model(STACK2_XML)
        >>> mujoco.MjModel.from_xml_path(path).nbody > 0
        True
    """
    tree = ET.parse(xml_path)
    root = tree.getroot()
    for compiler in root.iter("compiler"):
        for attr in ("meshdir", "texturedir"):
            if attr in compiler.attrib:
                compiler.set(attr, str((FETCH_ASSET_DIR / compiler.get(attr)).resolve()))
    for include in root.iter("include"):
        include.set("file", str((FETCH_ASSET_DIR / include.get("file")).resolve()))
    text = ET.tostring(root, encoding="unicode")

    out_dir = (
        Path(cache_dir) if cache_dir is not None else Path(tempfile.gettempdir()) / "torchrl_mega_models"
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    out = out_dir / f"{Path(xml_path).stem}-{digest}.xml"
    if not out.exists():
        fd, tmp = tempfile.mkstemp(dir=out_dir, suffix=".xml.tmp")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, out)
    return str(out)


class FetchPickAndPlaceHeightEnv(MujocoFetchPickAndPlaceEnv):
    """``FetchPickAndPlace-v4`` whose desired goals are all at a height drawn from ``height_range``.

    Goal x and y are as in the original (gripper start + U(-0.15, 0.15)); z is
    ``height_offset + U(low, high)``, where ``height_offset`` is the block's resting height on the table.
    Everything else (observation, sparse reward with a 5 cm threshold, ``info["is_success"]``,
    rendering) is the original env's.

    Args:
        height_range: ``(low, high)`` of the goal height above the block's resting height, in metres.
            The default ``(0, 0.45)`` is the original's air range; the Hard task uses ``(0.2, 0.45)``.
        reward_type: ``"sparse"`` (-1 / 0) or ``"dense"`` (negative distance), as in the original.
        **kwargs: passed to ``MujocoFetchPickAndPlaceEnv`` (``render_mode``, ``width``, ``height``, ...).

    Example:
        >>> import gymnasium as gym
        >>> import torchrl_mega.envs  # registers the ids
        >>> env = gym.make("torchrl_mega/FetchPickAndPlaceHard-v0")
        >>> obs, _ = env.reset(seed=0)
        >>> bool(0.2 <= obs["desired_goal"][2] - env.unwrapped.height_offset <= 0.45)
        True
    """

    def __init__(
        self, height_range: Sequence[float] = (0.0, 0.45), reward_type: str = "sparse", **kwargs: Any
    ) -> None:
        low, high = (float(h) for h in height_range)
        if not (np.isfinite(low) and np.isfinite(high) and 0.0 <= low <= high):
            raise ValueError(f"height_range must satisfy 0 <= low <= high, got {tuple(height_range)}")
        self.height_range = (low, high)
        super().__init__(reward_type=reward_type, **kwargs)
        EzPickle.__init__(self, height_range=self.height_range, reward_type=reward_type, **kwargs)

    def _sample_goal(self) -> np.ndarray:
        goal = self.initial_gripper_xpos[:3] + self.np_random.uniform(
            -self.target_range, self.target_range, size=3
        )
        goal += self.target_offset
        goal[2] = self.height_offset + self.np_random.uniform(*self.height_range)
        return goal.copy()


class FetchStack2Env(MujocoFetchEnv, EzPickle):
    """Fetch arm and two 5 cm blocks that must be moved into a two-block stack at a goal on the table.

    The defaults follow the authors' reference code, which produced the paper's figures; where it
    differs from appendix C.1 the appendix's version is an option:

    * Goal region. The goal puts ``object0`` (bottom) at a point on the table and ``object1`` (top)
      exactly 5 cm above it, so both blocks have to move. ``goal_region="reference"`` (default) draws
      the bottom target's x, y uniformly in a 20 cm square (half-width ``target_range`` = 0.10)
      centred on the gripper's start position, (1.342, 0.749); ``"appendix"`` uses the appendix's
      30 cm square (half-width 0.15) at the table's centre, (1.3, 0.75).
    * Block heights. With ``clamp_block_height=True`` (reference, default) each block's z is read as at
      least its resting height on the table, in the observation (its position and its position
      relative to the gripper) and in the achieved goal: a block knocked to the floor reads as lying on
      the table at its x, y. ``False`` reports the true height (the appendix does not say).
    * Block velocities. ``relative_block_velocity=False`` (reference, default) reports each block's
      absolute linear velocity; ``True`` subtracts the gripper's, as gymnasium's single-block Fetch
      envs do.
    * Goals near the blocks. Neither the reference nor the appendix keeps targets away from the blocks'
      starts, so ``min_goal_block_distance=0.0`` (default) allows them anywhere in the region. A
      positive value (this package's earlier rule used 0.075) redraws goals whose bottom target lies
      closer than that, in x-y, to either block's start.

    Blocks start uniformly in 6 cm squares (``U(-0.03, 0.03)`` in x and y) around (1.3, 0.6) for
    ``object0`` and (1.3, 0.9) for ``object1``, resting on the table.

    Goal layout (``desired_goal`` and ``achieved_goal``, 6 values): ``[object0 xyz, object1 xyz]``.

    Observation (40 values): gripper position (3), finger joints (2), gripper linear velocity (3),
    finger velocities (2), then for each block its position (3), position relative to the gripper
    (3), rotation as XYZ Euler angles (3), linear velocity (3) and angular velocity (3). Velocities are
    per env step (multiplied by ``dt``), as in the Fetch base env.

    Success and reward: a step is successful only when *each* block is within ``distance_threshold``
    (5 cm) of its own target; the sparse reward is 0 then and -1 otherwise. Training episodes do not
    terminate: ``info["is_success"]`` reports the current step, and evaluation judges an episode by
    the success of its last (50th) step, i.e. the blocks must stay stacked.

    Args:
        reward_type: ``"sparse"`` (-1 / 0, the paper's) or ``"dense"`` (minus the sum of the two
            block-to-target distances).
        goal_region: ``"reference"`` (square around the gripper's start) or ``"appendix"`` (square
            at the table's centre).
        target_range: half-width of the square of bottom-block targets; ``None`` takes the region's
            (0.10 for ``"reference"``, 0.15 for ``"appendix"``).
        block_range: half-width of the square each block starts in.
        clamp_block_height: read block heights as at least the table-resting height.
        relative_block_velocity: report block linear velocities relative to the gripper.
        min_goal_block_distance: least x-y distance between the bottom target and each block's start.
        **kwargs: passed to ``MujocoFetchEnv`` (``render_mode``, ``width``, ``height``, ...).

    Example:
        >>> import gymnasium as gym
        >>> import torchrl_mega.envs  # registers the ids
        >>> env = gym.make("torchrl_mega/FetchStack2-v0")
        >>> obs, _ = env.reset(seed=0)
        >>> obs["observation"].shape, obs["desired_goal"].shape
        ((40,), (6,))
        >>> float(env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], {}))
        -1.0
        >>> appendix = gym.make("torchrl_mega/FetchStack2-v0", goal_region="appendix")
        >>> appendix.unwrapped.target_range
        0.15
    """

    #: Start centres (x, y) of object0 and object1.
    BLOCK_CENTRES = ((1.3, 0.6), (1.3, 0.9))
    #: Edge length of the cubes; the top target sits this far above the bottom one.
    BLOCK_SIZE = 0.05
    N_BLOCKS = 2
    #: Default half-width of the goal square for each ``goal_region``.
    GOAL_REGIONS = {"reference": 0.10, "appendix": 0.15}

    def __init__(
        self,
        reward_type: str = "sparse",
        goal_region: str = "reference",
        target_range: float | None = None,
        block_range: float = 0.03,
        clamp_block_height: bool = True,
        relative_block_velocity: bool = False,
        min_goal_block_distance: float = 0.0,
        **kwargs: Any,
    ) -> None:
        if reward_type not in ("sparse", "dense"):
            raise ValueError(f"reward_type must be 'sparse' or 'dense', got {reward_type!r}")
        if goal_region not in self.GOAL_REGIONS:
            raise ValueError(f"goal_region must be one of {sorted(self.GOAL_REGIONS)}, got {goal_region!r}")
        if target_range is None:
            target_range = self.GOAL_REGIONS[goal_region]
        if not float(target_range) >= 0.0 or not float(min_goal_block_distance) >= 0.0:
            raise ValueError(
                f"target_range and min_goal_block_distance must be >= 0, got {target_range}, "
                f"{min_goal_block_distance}"
            )
        self.goal_region = goal_region
        self.clamp_block_height = bool(clamp_block_height)
        self.relative_block_velocity = bool(relative_block_velocity)
        self.min_goal_block_distance = float(min_goal_block_distance)
        self._block_names = tuple(f"object{i}" for i in range(self.N_BLOCKS))
        initial_qpos = {
            "robot0:slide0": 0.405,
            "robot0:slide1": 0.48,
            "robot0:slide2": 0.0,
        }
        for name, (x, y) in zip(self._block_names, self.BLOCK_CENTRES, strict=True):
            initial_qpos[f"{name}:joint"] = [x, y, 0.425, 1.0, 0.0, 0.0, 0.0]
        MujocoFetchEnv.__init__(
            self,
            model_path=resolve_fetch_model(STACK2_XML),
            has_object=True,
            block_gripper=False,
            n_substeps=20,
            gripper_extra_height=0.2,
            target_in_the_air=False,
            target_offset=0.0,
            obj_range=float(block_range),
            target_range=float(target_range),
            distance_threshold=0.05,
            initial_qpos=initial_qpos,
            reward_type=reward_type,
            **kwargs,
        )
        EzPickle.__init__(
            self,
            reward_type=reward_type,
            goal_region=goal_region,
            target_range=target_range,
            block_range=block_range,
            clamp_block_height=clamp_block_height,
            relative_block_velocity=relative_block_velocity,
            min_goal_block_distance=min_goal_block_distance,
            **kwargs,
        )

    # -- goal-env interface ------------------------------------------------------------------------

    def _block_distances(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        a = np.asarray(achieved_goal, dtype=np.float64)
        d = np.asarray(desired_goal, dtype=np.float64)
        if a.shape != d.shape or a.shape[-1] != 3 * self.N_BLOCKS:
            raise ValueError(f"goals must both be [..., {3 * self.N_BLOCKS}], got {a.shape} and {d.shape}")
        delta = (a - d).reshape(*a.shape[:-1], self.N_BLOCKS, 3)
        return np.linalg.norm(delta, axis=-1)

    def compute_reward(self, achieved_goal: np.ndarray, goal: np.ndarray, info: Any) -> np.ndarray:
        """Reward for goals of shape ``[..., 6]``: 0 where both blocks are within 5 cm, else -1.

        Vectorised over leading dimensions; ``info`` is unused.
        """
        dist = self._block_distances(achieved_goal, goal)
        if self.reward_type == "sparse":
            return -np.any(dist >= self.distance_threshold, axis=-1).astype(np.float32)
        return -dist.sum(axis=-1)

    def _is_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        dist = self._block_distances(achieved_goal, desired_goal)
        return np.all(dist < self.distance_threshold, axis=-1).astype(np.float32)

    # -- simulation --------------------------------------------------------------------------------

    def _env_setup(self, initial_qpos: dict) -> None:
        super()._env_setup(initial_qpos)
        m = self.model
        self._block_site_ids = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name) for name in self._block_names
        ]
        self._target_site_ids = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"target{i}") for i in range(self.N_BLOCKS)
        ]
        self._grip_site_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "robot0:grip")
        fingers = ("robot0:r_gripper_finger_joint", "robot0:l_gripper_finger_joint")
        joint_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in fingers]
        self._finger_qpos_adr = m.jnt_qposadr[joint_ids].copy()
        self._finger_dof_adr = m.jnt_dofadr[joint_ids].copy()
        table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "table0")
        self.table_centre = self.data.xpos[table][:2].copy()
        # The base set height_offset to object0's z after the setup steps: a block's resting height.

    def _reset_sim(self) -> bool:
        # Restore the settled initial state through MujocoRobotEnv, skipping MujocoFetchEnv's
        # single-object randomisation (it would draw object0 around the gripper).
        MujocoRobotEnv._reset_sim(self)
        for name, centre in zip(self._block_names, self.BLOCK_CENTRES, strict=True):
            qpos = self._utils.get_joint_qpos(self.model, self.data, f"{name}:joint")
            qpos[:2] = np.asarray(centre) + self.np_random.uniform(-self.obj_range, self.obj_range, size=2)
            self._utils.set_joint_qpos(self.model, self.data, f"{name}:joint", qpos)
        self._mujoco.mj_forward(self.model, self.data)
        return True

    def _sample_goal(self) -> np.ndarray:
        # initial_gripper_xpos is the gripper's position after the setup steps, before any episode.
        centre = self.initial_gripper_xpos[:2] if self.goal_region == "reference" else self.table_centre
        starts = np.stack([self.data.site_xpos[i][:2] for i in self._block_site_ids])
        for _ in range(1000):
            xy = centre + self.np_random.uniform(-self.target_range, self.target_range, size=2)
            if np.all(np.linalg.norm(starts - xy, axis=-1) >= self.min_goal_block_distance):
                break
        else:
            raise RuntimeError(
                "no Stack2 goal clear of the blocks found; is min_goal_block_distance too large?"
            )
        bottom = np.array([xy[0], xy[1], self.height_offset])
        top = bottom + np.array([0.0, 0.0, self.BLOCK_SIZE])
        return np.concatenate([bottom, top])

    def _get_obs(self) -> dict[str, np.ndarray]:
        m, d = self.model, self.data
        dt = self.n_substeps * m.opt.timestep
        grip_pos = d.site_xpos[self._grip_site_id].copy()
        grip_velp = self._utils.get_site_jacp(m, d, self._grip_site_id) @ d.qvel * dt
        parts = [grip_pos, d.qpos[self._finger_qpos_adr], grip_velp, d.qvel[self._finger_dof_adr] * dt]
        positions = []
        for site in self._block_site_ids:
            pos = d.site_xpos[site].copy()
            if self.clamp_block_height:
                # The reference code (behind the paper's figures) does this: a block on the floor
                # reads as on the table at its x, y, so achieved goals stay at goal heights.
                pos[2] = max(pos[2], self.height_offset)
            positions.append(pos)
            rot = rotations.mat2euler(d.site_xmat[site].reshape(3, 3))
            velp = self._utils.get_site_jacp(m, d, site) @ d.qvel * dt
            if self.relative_block_velocity:
                velp = velp - grip_velp
            velr = self._utils.get_site_jacr(m, d, site) @ d.qvel * dt
            parts += [pos, pos - grip_pos, rot, velp, velr]
        return {
            "observation": np.concatenate(parts),
            "achieved_goal": np.concatenate(positions),
            "desired_goal": np.asarray(self.goal, dtype=np.float64).copy(),
        }

    def _render_callback(self) -> None:
        # Target sites hang off the static floor0 body: place them at the goal in world coordinates.
        for i, site in enumerate(self._target_site_ids):
            body = self.model.site_bodyid[site]
            self.model.site_pos[site] = self.goal[3 * i : 3 * i + 3] - self.data.xpos[body]
        self._mujoco.mj_forward(self.model, self.data)
