"""A native batched PointMaze TorchRL env: N mazes stepped by one vectorised torch call, on CPU or GPU.

:class:`BatchedPointMazeEnv` is the TorchRL twin of ``torchrl_mega/PointMaze-v0`` as
``SerialEnv(N, make_torchrl_goal_env("torchrl_mega/PointMaze-v0"))`` gives it: the same keys, shapes,
dtypes (float32, as after ``DoubleToFloat``) and spec types, the same reward, success, termination,
50-step truncation and partial-reset semantics, without a Python loop over envs or a gymnasium round
trip. :class:`TorchPointMazeDynamics` is a torch port of
:class:`~torchrl_mega.envs.pointmaze.PointMazeDynamics` with the same float64 arithmetic, so it gives
bit-identical positions. (Simulating in float32 was measured to diverge: over 200 random steps 0.07% to
0.3% of 20,000 points ended in another cell, so the state is float64 on every device; MPS, which has no
float64, is not supported.)

Example:
    >>> import torch
    >>> env = BatchedPointMazeEnv(8, seed=0)
    >>> td = env.rollout(50)
    >>> td.shape, td["next", "truncated"][:, -1].all().item()
    (torch.Size([8, 50]), True)
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_mega.envs.goal_env import SUCCESS_KEY
from torchrl_mega.envs.pointmaze import (
    GOAL_CELL,
    GOAL_MARGIN,
    H_WALLS,
    HIGH,
    LOW,
    MAX_ACTION,
    MAX_PUSH_OFF,
    MAZE_SIZE,
    START_CELL,
    START_MARGIN,
    SUCCESS_DISTANCE,
    V_WALLS,
    cell_region,
)

SIM_DTYPE = torch.float64  # the dtype of positions and of the dynamics' arithmetic

__all__ = ["BatchedPointMazeEnv", "TorchPointMazeDynamics"]

DeviceType = torch.device | str | int | None


def _exact_round(v: torch.Tensor) -> torch.Tensor:
    """``floor(v + 0.5)`` without its rounding error (see ``pointmaze._exact_round``)."""
    c = torch.floor(v + 0.5)
    return c - (v < c - 0.5).to(v.dtype)


class TorchPointMazeDynamics:
    """Torch port of :class:`~torchrl_mega.envs.pointmaze.PointMazeDynamics` (same resolution of a move,
    the same floating-point operations in the same order), vectorised over any leading shape.

    It has no Python branch on the data (no host synchronisation on a GPU): the vertex check that the
    NumPy core skips when no point is near a vertex is always computed here, which changes nothing.

    Args:
        push_back: ``None`` (the reference's behaviour): blocked axes are pushed off their wall by the
            ``push`` distances given to :meth:`step`; a float: a fixed distance.
        max_action: actions are clipped to ``[-max_action, max_action]`` per axis (must be < 1).
        tol: tolerance when deciding which wall segment a path meets on a grid line.
        device: where the wall tables live (the device of the positions stepped).

    Example:
        >>> dyn = TorchPointMazeDynamics(push_back=1e-4)
        >>> dyn.step(torch.zeros(1, 2, dtype=torch.float64), torch.tensor([[0.0, -0.9]]))
        tensor([[ 0.0000, -0.4999]], dtype=torch.float64)
    """

    def __init__(
        self,
        push_back: float | None = None,
        max_action: float = MAX_ACTION,
        tol: float = 1e-9,
        *,
        device: DeviceType = None,
    ) -> None:
        if not 0.0 < max_action < 1.0:
            raise ValueError("max_action must be in (0, 1): the exact resolution assumes sub-cell moves")
        if push_back is not None and not 10 * tol <= push_back < 0.05:
            raise ValueError("push_back must be None or in [10 * tol, 0.05)")
        self.push_back = None if push_back is None else float(push_back)
        self.max_action = float(max_action)
        self.tol = float(tol)
        self.dtype = SIM_DTYPE
        self.device = torch.device("cpu" if device is None else device)
        self._n = MAZE_SIZE
        # Flat tables indexed by line * n + cell, as in the NumPy core.
        self._v = torch.as_tensor(V_WALLS.reshape(-1).copy(), device=self.device)
        self._h = torch.as_tensor(H_WALLS.reshape(-1).copy(), device=self.device)

    def _blocked(
        self, table: torch.Tensor, other: torch.Tensor, line: torch.Tensor, along: torch.Tensor
    ) -> torch.Tensor:
        n, tol = self._n, self.tol
        lo_u = torch.floor(along + (0.5 - tol))
        hi_u = torch.floor(along + (0.5 + tol))
        base = line * n
        blocked = table[(base + lo_u.clamp(0, n - 1)).long()] | table[(base + hi_u.clamp(0, n - 1)).long()]
        near = lo_u != hi_u  # within tol of a grid vertex: walls on the crossing line count too
        cross = hi_u.clamp(0, n) * n
        side = (
            other[(cross + (line - 1).clamp(0, n - 1)).long()] | other[(cross + line.clamp(0, n - 1)).long()]
        )
        return blocked | (near & side)

    def step(self, pos: torch.Tensor, action: torch.Tensor, push: torch.Tensor | None = None) -> torch.Tensor:
        """Move every point by its (clipped) action, stopping at and sliding along walls.

        Args:
            pos: positions ``[..., 2]`` inside ``[-0.5, 9.5]^2`` (cast to float64).
            action: moves ``[..., 2]`` (broadcast against ``pos``); clipped to ``max_action``.
            push: push-off distances ``[..., 2]`` of the blocked axes (required without ``push_back``).

        Returns:
            New float64 positions ``[..., 2]`` (the inputs are not modified).
        """
        pos = pos.to(self.dtype)
        act = action.to(self.dtype).clamp(-self.max_action, self.max_action)
        pos, act = torch.broadcast_tensors(pos, act)
        if self.push_back is None:
            if push is None:
                raise ValueError("push (the push-off distances) is required when push_back is None")
            push = push.to(self.dtype).expand_as(pos)
            ex, ey = push[..., 0], push[..., 1]
        else:
            ex = ey = self.push_back
        x0, y0 = pos[..., 0], pos[..., 1]
        dx, dy = act[..., 0], act[..., 1]
        n = self._n

        cx = _exact_round(x0).clamp(0, n - 1)
        cy = _exact_round(y0).clamp(0, n - 1)
        sx = torch.sign(dx)
        sy = torch.sign(dy)
        kx = cx + (dx > 0).to(self.dtype)
        ky = cy + (dy > 0).to(self.dtype)
        lx = kx - 0.5
        ly = ky - 0.5
        x1 = x0 + dx
        y1 = y0 + dy
        hit_x = ((x1 - lx) * sx >= 0) & (dx != 0)
        hit_y = ((y1 - ly) * sy >= 0) & (dy != 0)
        tx = ((lx - x0) / (dx + (dx == 0).to(self.dtype))).clamp_max(2.0)
        ty = ((ly - y0) / (dy + (dy == 0).to(self.dtype))).clamp_max(2.0)
        x_first = tx <= ty

        bx_free = hit_x & self._blocked(self._v, self._h, kx, y0 + tx * dy)
        by_free = hit_y & self._blocked(self._h, self._v, ky, x0 + ty * dx)
        bx_stay = hit_x & self._v[(kx * n + cy).long()]
        by_stay = hit_y & self._h[(ky * n + cx).long()]
        y_first = ~x_first
        block_x = (x_first & bx_free) | (y_first & ((by_free & bx_stay) | (~by_free & bx_free)))
        block_y = (y_first & by_free) | (x_first & ((bx_free & by_stay) | (~bx_free & by_free)))
        return torch.stack(
            (torch.where(block_x, lx - sx * ex, x1), torch.where(block_y, ly - sy * ey, y1)), -1
        )


class BatchedPointMazeEnv(EnvBase):
    """``num_envs`` PointMazes (Trott et al. 2019, as used by MEGA) in one TorchRL env, ``batch_size=[N]``.

    The same env as ``SerialEnv(N, make_torchrl_goal_env("torchrl_mega/PointMaze-v0"))``: float32
    ``observation``, ``achieved_goal`` (both the position) and ``desired_goal`` (Bounded on
    ``[-0.5, 9.5]``, shape ``[N, 2]``), ``is_success`` (Bounded [0, 1], ``[N, 1]``, 0 at reset), action
    Bounded ``[-0.95, 0.95]^2`` (clipped), reward ``[N, 1]`` (0 on success, distance < 0.15, else -1),
    boolean ``done`` / ``terminated`` / ``truncated`` ``[N, 1]``. ``terminated`` is False unless
    ``terminate_on_success``; ``truncated`` is set from step ``max_episode_steps`` of an episode on (the
    registered TimeLimit's rule). Starts are uniform in ``[-0.45, 0.5]^2`` and goals in
    ``[8.5, 9.325]^2`` (the reference's regions, ``regions="walls"``), a blocked move is pushed off its
    wall by U[0, 0.01) (the reference's), all drawn from the env's own seeded torch ``Generator`` on its
    device. Positions are simulated in float64 (bit-identical to the NumPy core; see the module notes).

    A partial reset (the ``"_reset"`` mask a collector passes for finished envs) resets only those envs;
    the others keep their position, goal and step count. ``reset(start=..., goal=...)`` (tensors ``[2]``
    or ``[N, 2]``) places the point or the goal of the envs being reset instead of sampling them, as the
    gymnasium env's ``reset(options={"start": ..., "goal": ...})`` does; the random numbers are drawn
    either way. The generator's draws are not the NumPy generator's: for the same seed the two envs give
    different episodes (same distributions); give both the same starts, goals, actions and push-offs
    for the same trajectories.

    Random numbers, per call: a reset draws ``torch.rand((N, 2, 2))`` (start and goal uniforms for every
    env, used where reset); a step draws ``torch.rand((N, 2))`` (the push-off uniforms, times
    ``max_push_off``, floored at ``10 * tol``, as the NumPy core does; drawn with a fixed ``push_back``
    too). Unlike the gymnasium env, a step does not reject non-finite actions (the check would
    synchronise with the GPU at every step).

    Args:
        num_envs: number of mazes ``N``.

    Keyword Args:
        device: the device of the env, its specs, its state and its generator (default CPU).
        max_episode_steps: episode length before truncation (the registered id's 50).
        distance_threshold: success radius.
        terminate_on_success: set ``terminated`` on success.
        push_back: ``None`` (default, the reference's random push-off); a float: a fixed push-back (the
            gymnasium env's ``push_back`` option).
        regions: ``"walls"`` (default, the reference's) or ``"cell"`` (margins from all sides of the cells).
        max_push_off: upper end of the random push-off.
        seed: seed of the generator (``set_seed`` reseeds it).

    Example:
        >>> import torch
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = BatchedPointMazeEnv(4, seed=0)
        >>> check_env_specs(env)
        >>> td = env.reset(start=torch.tensor([9.0, 9.0]), goal=torch.tensor([9.1, 9.0]))
        >>> td = env.rand_step(td)
        >>> td["next", "observation"].shape, td["next", "reward"].dtype
        (torch.Size([4, 2]), torch.float32)
    """

    # The gymnasium env's options it shares (what env.kwargs of a training config may set).
    KWARGS = ("distance_threshold", "terminate_on_success", "push_back", "regions")

    def __init__(
        self,
        num_envs: int = 1,
        *,
        device: DeviceType = None,
        max_episode_steps: int = 50,
        distance_threshold: float = SUCCESS_DISTANCE,
        terminate_on_success: bool = False,
        push_back: float | None = None,
        regions: str = "walls",
        max_push_off: float = MAX_PUSH_OFF,
        seed: int | None = None,
    ) -> None:
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be positive, got {num_envs}")
        if int(max_episode_steps) < 1:
            raise ValueError(f"max_episode_steps must be positive, got {max_episode_steps}")
        device = torch.device("cpu" if device is None else device)
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.distance_threshold = float(distance_threshold)
        self.terminate_on_success = bool(terminate_on_success)
        self.regions = regions
        dtype = self.dtype = SIM_DTYPE
        self.dynamics = TorchPointMazeDynamics(push_back=push_back, device=device)
        if not 10 * self.dynamics.tol < max_push_off < 0.05:
            raise ValueError("max_push_off must be in (10 * tol, 0.05)")
        self.max_push_off = float(max_push_off)
        self.min_push_off = 10.0 * self.dynamics.tol
        # Sampling boxes [low, high) of starts and goals, [2, 2]: (start, goal) x (x, y).
        regions_np = (
            cell_region(START_CELL, START_MARGIN, regions),
            cell_region(GOAL_CELL, GOAL_MARGIN, regions),
        )
        self._low = torch.tensor([r[0].tolist() for r in regions_np], dtype=dtype, device=device)
        self._high = torch.tensor([r[1].tolist() for r in regions_np], dtype=dtype, device=device)
        self._make_specs()
        n = self.num_envs
        self._pos = torch.zeros(n, 2, dtype=dtype, device=device)
        self._goal = torch.zeros(n, 2, dtype=dtype, device=device)
        self._steps = torch.zeros(n, dtype=torch.long, device=device)
        self._generator = torch.Generator(device=device)
        self._set_seed(seed)

    def _make_specs(self) -> None:
        shape, device = self.batch_size, self.device
        box = Bounded(LOW, HIGH, (*shape, 2), dtype=torch.float32, device=device)
        self.observation_spec = Composite(
            observation=box.clone(),
            achieved_goal=box.clone(),
            desired_goal=box.clone(),
            **{SUCCESS_KEY: Bounded(0.0, 1.0, (*shape, 1), dtype=torch.float32, device=device)},
            shape=shape,
            device=device,
        )
        self.action_spec = Bounded(-MAX_ACTION, MAX_ACTION, (*shape, 2), dtype=torch.float32, device=device)
        self.reward_spec = Unbounded((*shape, 1), dtype=torch.float32, device=device)
        flag = Categorical(2, (*shape, 1), dtype=torch.bool, device=device)
        self.done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=shape, device=device
        )

    # --- EnvBase API ---------------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self._generator.seed()  # non-deterministic, like an unseeded gymnasium env
        else:
            self._generator.manual_seed(int(seed))

    def _as_rows(self, name: str, value: Any) -> torch.Tensor:
        xy = torch.as_tensor(value, device=self.device).to(self.dtype)
        if xy.shape not in ((2,), (self.num_envs, 2)):
            raise ValueError(f"{name} must have shape [2] or [{self.num_envs}, 2], got {tuple(xy.shape)}")
        if not bool(((xy > LOW) & (xy < HIGH)).all()):
            raise ValueError(f"{name} must lie inside ({LOW}, {HIGH})^2")
        return xy.expand(self.num_envs, 2)

    def _reset(
        self,
        tensordict: TensorDictBase | None = None,
        *,
        start: Any = None,
        goal: Any = None,
        **kwargs: Any,
    ) -> TensorDictBase:
        n = self.num_envs
        reset = tensordict.get("_reset", None) if tensordict is not None else None
        mask = None if reset is None else reset.reshape(n).to(self.device)
        # One draw for every env whichever are reset: the stream does not depend on the mask, and the
        # selection below is a torch.where (no host synchronisation on a GPU).
        u = torch.rand((n, 2, 2), generator=self._generator, dtype=self.dtype, device=self.device)
        sampled = self._low + (self._high - self._low) * u
        new_pos = sampled[:, 0] if start is None else self._as_rows("start", start)
        new_goal = sampled[:, 1] if goal is None else self._as_rows("goal", goal)
        if mask is None:
            self._pos, self._goal = new_pos.clone(), new_goal.clone()
            self._steps = torch.zeros_like(self._steps)
        else:
            rows = mask.unsqueeze(-1)
            self._pos = torch.where(rows, new_pos, self._pos)
            self._goal = torch.where(rows, new_goal, self._goal)
            self._steps = torch.where(mask, torch.zeros_like(self._steps), self._steps)
        no = torch.zeros(n, 1, dtype=torch.bool, device=self.device)
        return self._output(torch.zeros(n, 1, dtype=torch.float32, device=self.device), no, no, no)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        u = torch.rand((self.num_envs, 2), generator=self._generator, dtype=self.dtype, device=self.device)
        push = (u * self.max_push_off).clamp_min_(self.min_push_off)
        pos = self.dynamics.step(self._pos, action, push)
        steps = self._steps + 1
        partial = tensordict.get("_step", None)
        if partial is not None:  # only the envs marked in "_step" move
            keep = partial.reshape(self.num_envs).to(self.device)
            pos = torch.where(keep.unsqueeze(-1), pos, self._pos)
            steps = torch.where(keep, steps, self._steps)
        self._pos, self._steps = pos, steps
        success = self._success().unsqueeze(-1)
        reward = success.to(torch.float32) - 1.0
        terminated = success & self.terminate_on_success
        truncated = (steps >= self.max_episode_steps).unsqueeze(-1)
        return self._output(success.to(torch.float32), terminated, truncated, terminated | truncated, reward)

    # --- helpers -------------------------------------------------------------------------------------
    def _success(self) -> torch.Tensor:
        # sqrt(dx^2 + dy^2) in float64, as the gymnasium env's np.linalg.norm computes it.
        d = self._pos - self._goal
        dist = torch.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
        return dist < self.distance_threshold

    def _output(
        self,
        success: torch.Tensor,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
        done: torch.Tensor,
        reward: torch.Tensor | None = None,
    ) -> TensorDictBase:
        pos = self._pos.to(torch.float32)
        out = {
            "observation": pos,
            "achieved_goal": pos.clone(),
            "desired_goal": self._goal.to(torch.float32),
            SUCCESS_KEY: success,
            "done": done,
            "terminated": terminated,
            "truncated": truncated,
        }
        if reward is not None:
            out["reward"] = reward
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    # --- state ---------------------------------------------------------------------------------------
    @property
    def position(self) -> torch.Tensor:
        """Current float64 positions ``[N, 2]`` (a copy)."""
        return self._pos.clone()

    @property
    def goal(self) -> torch.Tensor:
        """Current float64 desired goals ``[N, 2]`` (a copy)."""
        return self._goal.clone()

    @property
    def elapsed_steps(self) -> torch.Tensor:
        """Steps taken in each env's current episode ``[N]``."""
        return self._steps.clone()

    def compute_reward(self, achieved_goal: torch.Tensor, desired_goal: torch.Tensor) -> torch.Tensor:
        """The sparse reward over ``[..., 2]`` goals (0 within ``distance_threshold``, else -1)."""
        dist = torch.linalg.vector_norm(achieved_goal - desired_goal, dim=-1)
        return (dist < self.distance_threshold).to(achieved_goal.dtype) - 1.0
