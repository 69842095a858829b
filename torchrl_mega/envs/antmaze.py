"""The paper's AntMaze (Nachum et al. 2018's U-maze, as used by Trott et al. 2019 and MEGA) as a goal env.

A HIRO-style ant (torso sphere, four two-hinge legs, eight motors with torques in +-30) walks in a
U-shaped corridor built from a block map. At the default ``scaling=8`` the free space is [-4, 20]^2,
the ant starts at (0, 0) and the corridor runs (0, 0) -> (16, 0) -> (16, 16) -> (0, 16); desired goals
are uniform in [-3.5, 3.5] x [12.5, 19.5]. ``scaling=2`` gives the maze of Florensa et al. 2018 (a quarter
of the size in each direction, the ant unchanged).

The MJCF is generated in code from the block map (:func:`antmaze_xml`) and cached on disk by content
hash, because gymnasium's ``MujocoEnv`` loads models from a path.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import mujoco
import numpy as np
from gymnasium import spaces, utils
from gymnasium.envs.mujoco import MujocoEnv

__all__ = ["U_MAZE", "AntMazeEnv", "antmaze_xml", "maze_cells"]

# The U-maze drawn as seen from above: the top line is the highest y. '#' is a wall block, '.' open,
# 'S' the start cell (placed at the origin), 'G' the cell the default desired-goal region is centred on.
U_MAZE: tuple[str, ...] = (
    "#####",
    "#G..#",
    "###.#",
    "#S..#",
    "#####",
)

# Ant facts (the standard MuJoCo ant, as in HIRO): the torso sphere of radius 0.25 starts 0.75 above the
# floor; each leg is a 0.2 + 0.2 long upper part and a 0.4 long lower part along its diagonal, capsules of
# radius 0.08. Per leg: index, diagonal direction, ankle axis and ankle range in degrees. Signs follow the
# standard ant so that qpos[7:15] means what it means there.
_LEGS: tuple[tuple[int, tuple[int, int], str, str], ...] = (
    (1, (1, 1), "-1 1 0", "30 70"),  # front left
    (2, (-1, 1), "1 1 0", "-70 -30"),  # front right
    (3, (-1, -1), "-1 1 0", "-70 -30"),  # back left
    (4, (1, -1), "1 1 0", "30 70"),  # back right
)
# HIRO's actuator order (hip_4 first), so action indices match that ant.
_ACTUATED_JOINTS = ("hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3")
_TORSO_HEIGHT = 0.75
_TORSO_RADIUS = 0.25
_CTRL_LIMIT = 30.0


def maze_cells(maze_map: Sequence[str], scaling: float) -> dict[str, np.ndarray]:
    """Cell centres of a block map in world coordinates.

    The start cell 'S' sits at the origin, x grows to the right along a line and y grows upwards (the last
    line of ``maze_map`` is the lowest y).

    Args:
        maze_map: lines of equal length over the characters '#', '.', 'S', 'G' (exactly one 'S').
        scaling: side length of one block.

    Returns:
        ``{"walls": [n_w, 2], "free": [n_f, 2], "start": [2], "goal": [2]}`` (float64); "goal" is the
        centre of the 'G' cell, or of 'S' when the map has no 'G'.

    Example:
        >>> cells = maze_cells(U_MAZE, 8.0)
        >>> cells["walls"].shape, cells["free"].shape, cells["goal"].tolist()
        ((18, 2), (7, 2), [0.0, 16.0])
    """
    rows = [str(r) for r in maze_map]
    if not rows or len({len(r) for r in rows}) != 1:
        raise ValueError("maze_map must be a non-empty list of lines of equal length")
    if set("".join(rows)) - set("#.SG"):
        raise ValueError(f"maze_map may only contain '#', '.', 'S', 'G', got {sorted(set(''.join(rows)))}")
    grid = np.array([list(r) for r in rows[::-1]])  # grid[iy, ix], iy = 0 is the lowest y
    starts = np.argwhere(grid == "S")
    if len(starts) != 1:
        raise ValueError("maze_map needs exactly one start cell 'S'")
    origin = starts[0]
    goals = np.argwhere(grid == "G")

    def centres(idx: np.ndarray) -> np.ndarray:
        # idx rows are (iy, ix): swap to (x, y) and shift the start cell onto the origin.
        return ((idx[:, ::-1] - origin[::-1]) * float(scaling)).astype(np.float64).reshape(-1, 2)

    return {
        "walls": centres(np.argwhere(grid == "#")),
        "free": centres(np.argwhere(grid != "#")),
        "start": centres(starts)[0],
        "goal": centres(goals[:1] if len(goals) else starts)[0],
    }


def _fmt(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _leg_xml(index: int, direction: tuple[int, int], ankle_axis: str, ankle_range: str) -> str:
    dx, dy = direction
    hip = (0.2 * dx, 0.2 * dy)
    foot = (0.4 * dx, 0.4 * dy)
    return f"""
      <body name="leg_{index}" pos="0 0 0">
        <geom name="aux_{index}_geom" type="capsule" size="0.08" fromto="0 0 0 {_fmt(*hip)} 0"/>
        <body name="aux_{index}" pos="{_fmt(*hip)} 0">
          <joint name="hip_{index}" type="hinge" axis="0 0 1" range="-30 30"/>
          <geom name="leg_{index}_geom" type="capsule" size="0.08" fromto="0 0 0 {_fmt(*hip)} 0"/>
          <body name="lower_leg_{index}" pos="{_fmt(*hip)} 0">
            <joint name="ankle_{index}" type="hinge" axis="{ankle_axis}" range="{ankle_range}"/>
            <geom name="ankle_{index}_geom" type="capsule" size="0.08" fromto="0 0 0 {_fmt(*foot)} 0"/>
          </body>
        </body>
      </body>"""


def antmaze_xml(maze_map: Sequence[str] = U_MAZE, scaling: float = 8.0, goal_radius: float = 1.0) -> str:
    """MJCF of the ant in a maze built from a block map.

    Physics follow HIRO's ant: RK4 with timestep 0.02; joint armature 1 and damping 1; geom density 5,
    friction (1, 0.5, 0.5), margin 0.01, solref (0.02, 1), solimp (0.8, 0.8, 0.01) (also on floor and walls,
    which in HIRO inherit the ant file's geom defaults); motors with gear 1 and ctrlrange +-30. Ant geoms
    collide only with the floor and the walls (conaffinity 0), as in the standard ant. Each wall block
    is a box of half-size ``scaling / 2`` in x and y centred on its cell and ``0.5 * scaling`` tall (HIRO's
    maze height), but at least 2: the MEGA authors' small maze keeps the 0.5 ratio (walls 1 high), and a
    30 N horizontal push lifts the ant (torso at 0.75) over such a wall, which a 2 high wall stops. A
    non-colliding site ``goal`` (a flat disc of radius ``goal_radius``) marks the desired goal in renders.

    Args:
        maze_map: block map, see :func:`maze_cells`.
        scaling: side length of one block.
        goal_radius: radius of the rendered goal marker (use the success distance).

    Returns:
        The MJCF document as a string.

    Example:
        >>> import mujoco
        >>> model = mujoco.MjModel.from_xml_string(antmaze_xml(scaling=8.0))
        >>> model.nq, model.nv, model.nu
        (15, 14, 8)
    """
    cells = maze_cells(maze_map, scaling)
    s = float(scaling)
    wall_height = max(0.5 * s, 2.0)
    walls = "\n".join(
        f'    <geom name="wall_{i}" type="box" pos="{_fmt(x, y, wall_height / 2)}" '
        f'size="{_fmt(s / 2, s / 2, wall_height / 2)}" material="wall" rgba="0.45 0.45 0.5 1" '
        'contype="1" conaffinity="1"/>'
        for i, (x, y) in enumerate(cells["walls"])
    )
    everything = np.concatenate([cells["walls"], cells["free"]])
    centre = (everything.min(0) + everything.max(0)) / 2
    floor_half = (everything.max(0) - everything.min(0)) / 2 + s
    legs = "".join(_leg_xml(*leg) for leg in _LEGS)
    ctrl = _fmt(-_CTRL_LIMIT, _CTRL_LIMIT)
    motors = "\n".join(
        f'    <motor name="{j}" joint="{j}" gear="1" ctrllimited="true" ctrlrange="{ctrl}"/>'
        for j in _ACTUATED_JOINTS
    )
    return f"""<mujoco model="antmaze">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="0.02" integrator="RK4"/>
  <default>
    <joint limited="true" armature="1" damping="1"/>
    <geom condim="3" conaffinity="0" density="5.0" friction="1 0.5 0.5" margin="0.01" solref="0.02 1"
          solimp="0.8 0.8 0.01" rgba="0.8 0.6 0.4 1"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.15 0.2 0.25" rgb2="0.25 0.3 0.35"
             width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="{_fmt(*(floor_half / 2))}"/>
    <material name="wall" specular="0" shininess="0"/>
  </asset>
  <visual>
    <map znear="0.01"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <worldbody>
    <light name="sun" directional="true" pos="{_fmt(centre[0], centre[1], 10 * s)}" dir="0 0 -1"
           diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <geom name="floor" type="plane" pos="{_fmt(centre[0], centre[1], 0)}" size="{_fmt(*floor_half, 1)}"
          material="floor" rgba="1 1 1 1" contype="1" conaffinity="1"/>
{walls}
    <site name="goal" type="cylinder" pos="{_fmt(*cells["goal"], 0.01)}" size="{_fmt(goal_radius, 0.01)}"
          rgba="1 0.2 0.2 0.5"/>
    <body name="torso" pos="{_fmt(*cells["start"], _TORSO_HEIGHT)}">
      <joint name="root" type="free" limited="false" armature="0" damping="0" margin="0.01"/>
      <geom name="torso_geom" type="sphere" size="{_TORSO_RADIUS}"/>{legs}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


def _cached_xml_path(xml: str) -> str:
    """Write ``xml`` once to a cache file named by its hash and return the path."""
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    digest = hashlib.sha256(xml.encode()).hexdigest()[:16]
    for base in (Path(root) / "torchrl_mega", Path(tempfile.gettempdir()) / "torchrl_mega"):
        path = base / f"antmaze_{digest}.xml"
        try:
            if not path.exists():
                base.mkdir(parents=True, exist_ok=True)
                # Parallel env workers may race here: write to a private file and rename atomically.
                fd, tmp = tempfile.mkstemp(dir=base, suffix=".xml")
                with os.fdopen(fd, "w") as f:
                    f.write(xml)
                os.replace(tmp, path)
            return str(path)
        except OSError:
            continue
    raise OSError("could not write the AntMaze model to a cache directory")


def _default_success_distance(scaling: float) -> float:
    return max(0.125 * scaling, 0.5)


class AntMazeEnv(MujocoEnv, utils.EzPickle):
    """AntMaze as a gymnasium goal env: a HIRO ant in a U-maze with sparse goal-reaching reward.

    Observation dict (all float64):

    - ``observation`` (30,): qpos[:15] (torso xyz, torso quaternion wxyz, 8 joint angles), qvel[:14] and
      ``0.001 * t`` with t the number of steps taken in the episode (0 after reset).
    - ``achieved_goal`` (2,): torso (x, y).
    - ``desired_goal`` (2,): drawn at reset, uniform in [goal_low, goal_high] (or on the coverage grid,
      see ``goal_distribution``).

    Reward is 0 when ``||achieved - desired|| < success_distance`` and -1 otherwise; ``info["is_success"]``
    is the same test as a float. Episodes do not terminate on success unless ``terminate_on_success``
    (the paper's evaluation episodes end on success); the registered ids truncate after 500 steps.
    Reset: qpos = initial qpos + U(-0.1, 0.1) on every coordinate (torso z and quaternion included, the
    quaternion then renormalised), qvel = 0.1 * N(0, 1).

    Defaults that depend on ``scaling`` (8 for the paper's maze, 2 for Florensa et al. 2018's):

    - goal region: the 'G' cell centre +- ``7/16 * scaling`` (scaling 8: [-3.5, 3.5] x [12.5, 19.5];
      scaling 2: [-0.875, 0.875] x [3.125, 4.875]).
    - success distance: ``max(scaling / 8, 0.5)``: 1.0 at scaling 8 and 0.5 at scaling 2. The ant does not
      shrink with the maze, so a threshold of ``scaling / 8 = 0.25`` (the torso radius) would ask for
      precision the paper's large maze never needs; 0.5 is also the threshold the MEGA authors' code uses
      for the small maze.

    Args:
        scaling: side length of a maze block (8 for AntMaze, 2 for the small maze).
        success_distance: success threshold on the xy distance; default as above.
        goal_low: lower corner of the desired-goal region; default as above.
        goal_high: upper corner of the desired-goal region; default as above.
        goal_distribution: "region" (uniform in [goal_low, goal_high]) or "coverage" (uniform over a
            4 x 4 grid in every open cell, offsets ``scaling * (+-1/8, +-3/8)`` from its centre: at scaling
            2 this is the 112-point grid Florensa et al. 2018 measure coverage on, which the paper's
            appendix D.5 uses as the small maze's desired-goal distribution).
        terminate_on_success: end the episode (terminated=True) on success, as in evaluation.
        frame_skip: physics steps (of 0.02 s) per env step.
        maze_map: block map, see :func:`maze_cells`.
        render_mode: None, "human", "rgb_array", "depth_array" or "rgbd_tuple". Off-screen modes need an
            OpenGL backend: set ``MUJOCO_GL=egl`` (or ``osmesa``) on headless machines.
        width: render width in pixels.
        height: render height in pixels.

    Example:
        >>> import gymnasium as gym
        >>> import torchrl_mega.envs
        >>> env = gym.make("torchrl_mega/AntMaze-v0")
        >>> obs, info = env.reset(seed=0)
        >>> obs["observation"].shape, env.action_space.high[0]
        ((30,), np.float32(30.0))
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> reward == env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        np.True_
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array", "rgbd_tuple"], "render_fps": 10}

    def __init__(
        self,
        scaling: float = 8.0,
        success_distance: float | None = None,
        goal_low: Sequence[float] | None = None,
        goal_high: Sequence[float] | None = None,
        goal_distribution: Literal["region", "coverage"] = "region",
        terminate_on_success: bool = False,
        frame_skip: int = 5,
        maze_map: Sequence[str] = U_MAZE,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
    ) -> None:
        utils.EzPickle.__init__(
            self,
            scaling,
            success_distance,
            goal_low,
            goal_high,
            goal_distribution,
            terminate_on_success,
            frame_skip,
            maze_map,
            render_mode,
            width,
            height,
        )
        if scaling <= 0:
            raise ValueError(f"scaling must be positive, got {scaling}")
        if goal_distribution not in ("region", "coverage"):
            raise ValueError(f"goal_distribution must be 'region' or 'coverage', got {goal_distribution!r}")
        self.scaling = float(scaling)
        self.maze_map = tuple(str(r) for r in maze_map)
        cells = maze_cells(self.maze_map, self.scaling)
        self.wall_centers: np.ndarray = cells["walls"]
        self.free_centers: np.ndarray = cells["free"]
        self.success_distance = float(
            _default_success_distance(self.scaling) if success_distance is None else success_distance
        )
        half = 7.0 / 16.0 * self.scaling
        low = cells["goal"] - half if goal_low is None else goal_low
        high = cells["goal"] + half if goal_high is None else goal_high
        self.goal_low = low = np.asarray(low, dtype=np.float64)
        self.goal_high = high = np.asarray(high, dtype=np.float64)
        if low.shape != (2,) or high.shape != (2,) or np.any(low > high):
            raise ValueError(f"bad goal region [{low}, {high}]")
        self.goal_distribution = goal_distribution
        offsets = self.scaling * np.array([-3, -1, 1, 3]) / 8.0
        grid = np.stack(np.meshgrid(offsets, offsets, indexing="ij"), -1).reshape(-1, 2)
        self.coverage_goals: np.ndarray = (self.free_centers[:, None, :] + grid[None]).reshape(-1, 2)
        self.terminate_on_success = bool(terminate_on_success)

        xml = antmaze_xml(self.maze_map, self.scaling, goal_radius=self.success_distance)
        # render_fps must equal 1 / dt, which depends on frame_skip (MujocoEnv asserts it).
        self.metadata = {**type(self).metadata, "render_fps": int(np.round(1.0 / (0.02 * frame_skip)))}
        free_extent = (self.free_centers.max(0) - self.free_centers.min(0)).max() + self.scaling
        MujocoEnv.__init__(
            self,
            _cached_xml_path(xml),
            frame_skip,
            observation_space=None,
            render_mode=render_mode,
            width=width,
            height=height,
            default_camera_config={
                # Top-down view of the whole free space.
                "distance": 1.5 * free_extent,
                "elevation": -90.0,
                "azimuth": 90.0,
                "lookat": np.array([*((self.free_centers.max(0) + self.free_centers.min(0)) / 2), 0.0]),
            },
        )
        self._goal_site = self.model.site("goal").id
        self._t = 0
        self._goal = self.goal_low.copy()
        obs_dim = 15 + 14 + 1
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-np.inf, np.inf, (obs_dim,), np.float64),
                "achieved_goal": spaces.Box(-np.inf, np.inf, (2,), np.float64),
                "desired_goal": spaces.Box(-np.inf, np.inf, (2,), np.float64),
            }
        )

    # ---- goal-env API -------------------------------------------------------------------------------
    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray:
        """Sparse reward, vectorised over leading dims: 0 where ``||ag - dg|| < success_distance``, else -1.

        Args:
            achieved_goal: array [..., 2].
            desired_goal: array [..., 2] (broadcast against ``achieved_goal``).
            info: unused (kept for the goal-env signature).

        Returns:
            float64 array of shape [...] (a 0-d array for single goals).
        """
        d = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        return (d < self.success_distance).astype(np.float64) - 1.0

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray:
        """Termination, vectorised like :meth:`compute_reward`: success if ``terminate_on_success``."""
        success = self.compute_reward(achieved_goal, desired_goal, info) == 0.0
        return success & self.terminate_on_success

    def compute_truncated(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray:
        """Never truncates by itself (the TimeLimit wrapper does), vectorised like :meth:`compute_reward`."""
        return np.zeros(np.broadcast_shapes(np.shape(achieved_goal), np.shape(desired_goal))[:-1], dtype=bool)

    # ---- geometry helpers ---------------------------------------------------------------------------
    def is_free(self, xy: Any) -> np.ndarray:
        """Whether points [..., 2] lie in an open cell of the block map (not inside a wall block)."""
        xy = np.asarray(xy, dtype=np.float64)
        # Cell index relative to the start cell; cell k spans [k - 1/2, k + 1/2) * scaling.
        idx = np.floor(xy / self.scaling + 0.5)
        free = np.round(self.free_centers / self.scaling)
        return (idx[..., None, :] == free).all(-1).any(-1)

    # ---- MujocoEnv hooks ----------------------------------------------------------------------------
    def _step_mujoco_simulation(self, ctrl: np.ndarray, n_frames: int) -> None:
        # MujocoEnv also runs mj_rnePostConstraint for contact forces; the observation has none.
        self.data.ctrl[:] = ctrl
        mujoco.mj_step(self.model, self.data, nstep=n_frames)

    def _get_obs(self) -> dict[str, np.ndarray]:
        qpos, qvel = self.data.qpos, self.data.qvel
        observation = np.concatenate([qpos[:15], qvel[:14], [0.001 * self._t]])
        return {
            "observation": observation,
            "achieved_goal": qpos[:2].copy(),
            "desired_goal": self._goal.copy(),
        }

    def _info(self, obs: dict[str, np.ndarray]) -> dict[str, Any]:
        success = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"]) == 0.0)
        return {"is_success": success}

    def _sample_goal(self) -> np.ndarray:
        if self.goal_distribution == "coverage":
            return self.coverage_goals[self.np_random.integers(len(self.coverage_goals))].copy()
        return self.np_random.uniform(self.goal_low, self.goal_high).astype(np.float64)

    def reset_model(self) -> dict[str, np.ndarray]:
        rng = self.np_random
        qpos = self.init_qpos + rng.uniform(-0.1, 0.1, self.model.nq)
        qpos[3:7] /= np.linalg.norm(qpos[3:7])
        qvel = self.init_qvel + 0.1 * rng.standard_normal(self.model.nv)
        self._goal = self._sample_goal()
        self.model.site_pos[self._goal_site, :2] = self._goal
        self._t = 0
        self.set_state(qpos, qvel)
        return self._get_obs()

    def _get_reset_info(self) -> dict[str, Any]:
        return self._info(self._get_obs())

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Apply the eight torques (clipped to +-30 by the actuators) for ``frame_skip`` physics steps."""
        self.do_simulation(action, self.frame_skip)
        self._t += 1
        obs = self._get_obs()
        info = self._info(obs)
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        terminated = bool(self.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info))
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    def render(self) -> Any:
        """Render with gymnasium's MuJoCo renderer; raises a RuntimeError naming MUJOCO_GL if no GL works."""
        try:
            return super().render()
        except Exception as e:  # the GL backends raise many unrelated types
            backend = os.environ.get("MUJOCO_GL")
            raise RuntimeError(
                "AntMazeEnv could not render: no usable OpenGL context. On a headless machine set "
                f"MUJOCO_GL=egl (or osmesa) before creating the env (MUJOCO_GL={backend!r})."
            ) from e
