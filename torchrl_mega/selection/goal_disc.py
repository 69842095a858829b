"""GoalDisc baseline (appendix C, "Goal Selection and Baselines" 3): goals of intermediate difficulty.

Florensa et al. (2018)'s GOID criterion adapted to MEGA's setting: a discriminator ``D(s0, g)`` predicts
whether an episode starting in ``s0`` achieves behavioural goal ``g`` at some step; the candidate whose
prediction is closest to 0.5 is pursued.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import NestedKey
from torch import nn
from torchrl.data import ReplayBuffer

from torchrl_mega.agent.networks import make_mlp
from torchrl_mega.keys import GoalKeys
from torchrl_mega.selection.cutoff import QCutoff
from torchrl_mega.selection.selectors import (
    Candidates,
    CandidateSelector,
    QFunction,
    as_q_function,
    masked_argmin,
    on_cadence,
    q_function_device,
)

__all__ = ["GoalDiscSelector"]


class GoalDiscSelector(CandidateSelector):
    """The candidate of most intermediate predicted difficulty: ``argmin |D(s0, g) - 0.5|``; no cutoff.

    ``D = sigmoid(MLP(concat(s0, g)))`` on the raw (not normalised) start observation and goal, as the
    reference. The MLP has the critic's architecture (``hidden`` widths, LayerNorm, GELU, orthogonal init):
    pass the critic's ``hidden`` and ``layer_norm`` (the factory fills them from ``agent.hidden`` and
    ``agent.layer_norm``); nothing is read from the agent. It learns from finished training episodes, handed
    over by the goal-selection transform through :meth:`episode_end` (start observation, behavioural goal,
    and the target: whether that goal was achieved during the episode), kept in a ring of the ``history``
    (200) most recent.
    Every ``train_every`` (250) optimisation calls (calls 250, 500, ...: the training loop's calls, made every
    ``optimize_every`` env steps from the first env step, before the agent's first update too), once
    more than ``batch_size`` episodes were recorded, it takes ``train_steps`` (1) Adam steps of binary cross
    entropy, each on ``batch_size`` (100) episodes drawn with replacement from that ring. The target is
    whether the goal was achieved at any step, the last one included (``achieved`` of :meth:`episode_end`,
    as the reference's success predictor), unlike the intrinsic success the cutoff learns from.

    The paper uses no cutoff with GoalDisc (pass ``cutoff=None``, the default); one can be given for the
    ablation.

    The network, the Adam state and the episode ring are in the ``state_dict``.

    Args:
        replay: the replay buffer (candidates).
        q_function: ``Q(s, g, pi(s, g))`` (e.g. ``agent.q_value``), only if a cutoff is given; its module's
            device is the discriminator's default device. Optional.

    Keyword Args:
        obs_dim, goal_dim: input sizes.
        hidden: the critic's hidden widths. Defaults to ``(512, 512, 512)`` (the paper's critic).
        layer_norm: LayerNorm after each hidden layer, as the critic. Defaults to ``True``.
        train_every: optimisation steps between trainings. Defaults to 250.
        batch_size: episodes per training batch (drawn with replacement). Defaults to 100.
        history: most recent episodes kept. Defaults to 200.
        train_steps: Adam steps per training. Defaults to 1.
        lr: Adam learning rate. Defaults to 1e-3.
        cutoff: optional :class:`QCutoff`.
        num_candidates: ``N``. Defaults to 100.
        candidate_key: the stored entry candidates are drawn from. Defaults to ``keys.next("achieved_goal")``.
        keys: the :class:`~torchrl_mega.keys.GoalKeys` layout ``candidate_key`` defaults from.
        device: where the discriminator lives. Defaults to the Q function's (CPU without one).

    Example:
        >>> import torch
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> disc = GoalDiscSelector(rb, obs_dim=2, goal_dim=2, hidden=(32, 32), layer_norm=True)
        >>> disc.episode_end(torch.tensor([True, False]), torch.zeros(2, 2), torch.ones(2, 2))
        >>> loss = disc.train_discriminator()
        >>> disc.predict(torch.zeros(3, 2), torch.ones(3, 2)).shape
        torch.Size([3])
    """

    _mean_metrics = ("goal_disc_prediction",)

    def __init__(
        self,
        replay: ReplayBuffer,
        q_function: QFunction | nn.Module | None = None,
        *,
        obs_dim: int,
        goal_dim: int,
        hidden: Sequence[int] = (512, 512, 512),
        layer_norm: bool = True,
        train_every: int = 250,
        batch_size: int = 100,
        history: int = 200,
        train_steps: int = 1,
        lr: float = 1e-3,
        cutoff: QCutoff | None = None,
        num_candidates: int = 100,
        candidate_key: NestedKey | None = None,
        keys: GoalKeys | None = None,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__(
            replay,
            q_function,
            cutoff=cutoff,
            num_candidates=num_candidates,
            candidate_key=candidate_key,
            keys=keys,
        )
        if min(train_every, batch_size, history, train_steps) < 1:
            raise ValueError("train_every, batch_size, history and train_steps must be positive")
        self.obs_dim, self.goal_dim = int(obs_dim), int(goal_dim)
        self.train_every = int(train_every)
        self.batch_size = int(batch_size)
        self.history = int(history)
        self.train_steps = int(train_steps)
        device = torch.device(device) if device is not None else q_function_device(as_q_function(q_function))
        self.discriminator = make_mlp(
            self.obs_dim + self.goal_dim, 1, hidden=tuple(int(h) for h in hidden), layer_norm=bool(layer_norm)
        ).to(device)
        self.optimizer = torch.optim.Adam(self.discriminator.parameters(), lr=lr)
        self.register_buffer("_start", torch.zeros(self.history, self.obs_dim, device=device))
        self.register_buffer("_goal", torch.zeros(self.history, self.goal_dim, device=device))
        self.register_buffer("_success", torch.zeros(self.history, device=device))
        self.register_buffer("_written", torch.zeros((), dtype=torch.long))
        self.register_buffer("trainings", torch.zeros((), dtype=torch.long))
        self.last_loss = float("nan")

    @property
    def device(self) -> torch.device:
        return self._start.device

    @property
    def num_episodes(self) -> int:
        """Episodes in the ring (at most ``history``)."""
        return min(int(self._written), self.history)

    @property
    def num_recorded(self) -> int:
        """Episodes recorded since construction (training waits for more than ``batch_size``)."""
        return int(self._written)

    # -- the discriminator -----------------------------------------------------------------------------
    def logits(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """``[...]`` logits of ``D(s0, g)`` for raw ``observation [..., obs]`` and ``goal [..., G]``."""
        return self.discriminator(torch.cat([observation, goal], -1).to(self.device)).squeeze(-1)

    @torch.no_grad()
    def predict(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Predicted probability that an episode from ``observation`` achieves ``goal``: ``[...]``."""
        return torch.sigmoid(self.logits(observation, goal))

    @torch.no_grad()
    def _record(self, start: torch.Tensor, goal: torch.Tensor, success: torch.Tensor) -> None:
        for i in range(start.shape[0]):
            slot = int(self._written) % self.history
            self._start[slot] = start[i].to(self.device)
            self._goal[slot] = goal[i].to(self.device)
            self._success[slot] = float(success[i])
            self._written += 1

    def train_discriminator(self) -> float | None:
        """``train_steps`` BCE steps, each on ``batch_size`` episodes drawn with replacement from the ring of
        the most recent; returns the last loss (``None`` with no episode recorded)."""
        size = self.num_episodes
        if size == 0:
            return None
        loss = None
        for _ in range(self.train_steps):
            index = torch.randint(size, (self.batch_size,), device=self.device)
            logits = self.logits(self._start[index], self._goal[index])
            loss = nn.functional.binary_cross_entropy_with_logits(logits, self._success[index])
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
        self.trainings += 1
        self.last_loss = float(loss.detach())
        return self.last_loss

    # -- GoalSelector ----------------------------------------------------------------------------------
    def episode_end(
        self,
        intrinsic_success: torch.Tensor,
        start_observation: torch.Tensor | None = None,
        behavioural_goal: torch.Tensor | None = None,
        achieved: torch.Tensor | None = None,
    ) -> None:
        """Records finished episodes: the raw ``start_observation [k, obs]`` and ``behavioural_goal [k, G]``
        (the inputs) and ``achieved [k]``, whether the goal was reached at any step (the targets; without it,
        ``intrinsic_success [k]``)."""
        super().episode_end(intrinsic_success, start_observation, behavioural_goal)
        if start_observation is None or behavioural_goal is None:
            raise ValueError(
                "GoalDiscSelector learns from the start observation and behavioural goal of each finished "
                "episode: call episode_end(success, start_observation, behavioural_goal) (the "
                "GoalSelectionTransform does)"
            )
        target = intrinsic_success if achieved is None else achieved
        self._record(start_observation, behavioural_goal, target.reshape(-1))

    def optimization_step(self, step: int) -> None:
        """Trains the discriminator when ``step`` (1 at the first optimisation step) is on the cadence."""
        super().optimization_step(step)
        # As the reference: on the cadence only, and only once more than a batch of episodes was recorded.
        if on_cadence(step, self.train_every) and self.num_recorded > self.batch_size:
            self.train_discriminator()

    def _choose(self, ctx: Candidates) -> torch.Tensor:
        n, num = ctx.goals.shape[:2]
        obs = ctx.observation.unsqueeze(1).expand(n, num, ctx.observation.shape[-1])
        prediction = self.predict(obs, ctx.goals)
        ctx.extra["prediction"] = prediction
        index = masked_argmin((prediction - 0.5).abs(), ctx.valid)
        self._mean("goal_disc_prediction", prediction.gather(1, index[:, None]))
        return index

    def metrics(self) -> dict[str, float]:
        out = super().metrics()
        out["goal_disc_trainings"] = float(self.trainings)
        if self.last_loss == self.last_loss:
            out["goal_disc_loss"] = self.last_loss
        return out

    # -- state: the optimiser rides along in _extra_state ----------------------------------------------
    def get_extra_state(self) -> dict[str, Any]:
        # Copies: the optimiser updates its moment tensors in place, which would alter a saved state later.
        return {"optimizer": copy.deepcopy(self.optimizer.state_dict())}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        # Optimizer.load_state_dict keeps tensors of the right device and dtype as they are: copy, so that two
        # selectors loaded from one state never share (and jointly update) Adam's moments.
        self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))
