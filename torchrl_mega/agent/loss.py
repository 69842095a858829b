"""DDPG / TD3 losses with the paper's extras (appendix C, "Base Implementation").

TorchRL's :class:`~torchrl.objectives.DDPGLoss` and :class:`~torchrl.objectives.TD3Loss` extended with

- Bellman targets clipped to ``[-1 / (1 - gamma), 0]`` (the range of returns of a -1 / 0 reward),
  through :class:`ClippedTD0Estimator`;
- an l2 penalty on the actor's unscaled output, ``action_l2 * mean((pi(s, g) / max_action) ** 2)``;
- one interface, :meth:`critic_loss` / :meth:`actor_loss`, so the optimisation step can update the
  critic and the actor on their own cadences (TD3's policy delay).
"""

from __future__ import annotations

import copy
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictParams
from torch import nn
from torchrl.objectives import DDPGLoss, TD3Loss
from torchrl.objectives.utils import ValueEstimators
from torchrl.objectives.value import TD0Estimator


class ClippedTD0Estimator(TD0Estimator):
    """TD(0) target ``r + gamma * (1 - terminated) * V(s')`` clamped to ``[min_return, max_return]``.

    Keyword Args:
        min_return: lower bound of the target (``-1 / (1 - gamma)`` for -1 / 0 rewards).
        max_return: upper bound of the target (``0`` for -1 / 0 rewards).
        **kwargs: passed to :class:`~torchrl.objectives.value.TD0Estimator`.
    """

    def __init__(self, *, min_return: float | None, max_return: float | None, **kwargs):
        super().__init__(**kwargs)
        self.min_return = min_return
        self.max_return = max_return

    def value_estimate(self, tensordict, target_params=None, next_value=None, **kwargs):
        value = super().value_estimate(
            tensordict, target_params=target_params, next_value=next_value, **kwargs
        )
        return self.clip(value)

    def clip(self, value: torch.Tensor) -> torch.Tensor:
        """``value`` clamped to ``[min_return, max_return]`` (unchanged without bounds)."""
        if self.min_return is None and self.max_return is None:
            return value
        return value.clamp(self.min_return, self.max_return)


class ParamSlots:
    """Where the leaves of a flat parameter TensorDict live in a module, looked up once.

    :meth:`swapped` puts other tensors (target or detached parameters) in those slots for a ``with`` block and
    puts the module's own back afterwards, also on an exception: what ``TensorDict.to_module`` does as a
    context manager, without its general machinery (~100 us a call at 2 x 256; this ~20 us, most of it reading
    the leaves).

    Args:
        module: the module the keys are relative to (a loss's ``actor_network``, say).
        keys: the leaf keys of the parameter TensorDict, e.g. ``("module", "net", "0", "weight")``.
    """

    def __init__(self, module: nn.Module, keys: Sequence[tuple[str, ...]]) -> None:
        self.keys = [tuple(k) for k in keys]
        self.slots: list[tuple[dict, str]] = []
        for key in self.keys:
            owner = module.get_submodule(".".join(key[:-1]))
            store = owner._parameters if key[-1] in owner._parameters else owner._buffers
            self.slots.append((store, key[-1]))

    def holds(self, params: TensorDictBase) -> bool:
        """Whether the module's slots hold ``params``' own tensors (its first leaf is checked: a module whose
        parameters were replaced, e.g. by a conversion with ``torch.__future__``'s overwrite flag, fails)."""
        store, name = self.slots[0]
        return store[name] is params.get(self.keys[0])

    @contextmanager
    def swapped(self, params: TensorDictBase) -> Iterator[None]:
        tensors = [params.get(k) for k in self.keys]
        originals = [store[name] for store, name in self.slots]
        try:
            for (store, name), tensor in zip(self.slots, tensors, strict=True):
                store[name] = tensor
            yield
        finally:
            for (store, name), tensor in zip(self.slots, originals, strict=True):
                store[name] = tensor


def _plain(module: nn.Module) -> bool:
    """A TensorDictModule whose wrapped module maps its in_keys' tensors, positionally, to its one out_key's
    tensor (no keyword mapping of the inputs, no other method called)."""
    return (
        type(module) is TensorDictModule
        and len(module.out_keys) == 1
        and getattr(module, "_kwargs", None) is None
        and getattr(module, "method", None) is None
        and not getattr(module, "method_kwargs", None)
    )


def return_bounds(gamma: float, clip_target: bool) -> tuple[float | None, float | None]:
    """The range of discounted returns of a sparse -1 / 0 reward, or no bounds."""
    return (-1.0 / (1.0 - gamma), 0.0) if clip_target else (None, None)


class _GoalLossMixin:
    """What both losses add: the clipped estimator, the action penalty, and a deepcopy that trains."""

    def __deepcopy__(self, memo: dict):
        # TensorDictParams' copies ignore the memo, so a plain deepcopy gives the copy's parameter TensorDicts
        # tensors of their own while its networks (and an agent's optimisers, copied with the same memo) hold
        # other copies: gradients would reach tensors no optimiser steps and the rollout policy would never
        # change. Each leaf whose original was copied already (a network's parameter) becomes that copy; the
        # others enter the memo, so that what is copied later (an agent's optimisers) takes the same tensor.
        new = type(self).__new__(type(self))
        memo[id(self)] = new
        new.__dict__.update(copy.deepcopy(self.__dict__, memo))
        for name, params in self.named_children():
            if not isinstance(params, TensorDictParams):
                continue
            twin_params = getattr(new, name)
            for key, leaf in params.items(True, True):
                twin = memo.get(id(leaf))
                if twin is None:
                    memo[id(leaf)] = twin_params.get(key)
                elif twin is not twin_params.get(key):
                    twin_params.set(key, twin)
        new._erase_cache()  # detached views cached from the original's leaves
        return new

    def _setup_goal_loss(self, gamma: float, action_l2: float, max_action: float, clip_target: bool) -> None:
        self.gamma = float(gamma)
        self.action_l2 = float(action_l2)
        self.action_scale = float(max_action)
        self.min_return, self.max_return = return_bounds(self.gamma, clip_target)
        self._install_estimator()

    def _install_estimator(self) -> None:
        estimator = ClippedTD0Estimator(
            gamma=self.gamma,
            value_network=self._estimator_value_network(),
            min_return=self.min_return,
            max_return=self.max_return,
        )
        keys = self.tensor_keys
        estimator.set_keys(
            value=keys.state_action_value, reward=keys.reward, done=keys.done, terminated=keys.terminated
        )
        # Assigning ``loss.value_estimator = ...`` would be swallowed by nn.Module's submodule registration.
        self._value_estimator = estimator

    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams):
        """(Re)installs the clipped TD(0) estimator, the only one the paper's agent uses.

        Args:
            value_type: ``None`` or ``ValueEstimators.TD0``; anything else raises (a TD(lambda) target would
                need its own clipping).
            **hyperparams: ``gamma`` only.
        """
        if value_type is not None and ValueEstimators(value_type) is not ValueEstimators.TD0:
            raise NotImplementedError(
                f"{type(self).__name__} supports the clipped TD(0) target only, not {value_type}: "
                "use value_type=ValueEstimators.TD0 (or leave it out)"
            )
        unknown = set(hyperparams) - {"gamma"}
        if unknown:
            raise TypeError(
                f"{type(self).__name__}.make_value_estimator takes gamma only, got {sorted(unknown)}"
            )
        if "gamma" in hyperparams:
            self.gamma = float(hyperparams["gamma"])
            self.min_return, self.max_return = return_bounds(self.gamma, self.min_return is not None)
        self._install_estimator()
        return self

    def action_penalty(self, action: torch.Tensor) -> torch.Tensor:
        """The batch's mean penalty (a metric); :meth:`_actor_objective` applies it per sample."""
        return self.action_l2 * (action / self.action_scale).pow(2).mean()

    def _actor_objective(
        self, q: torch.Tensor, action: torch.Tensor, tensordict: TensorDictBase
    ) -> torch.Tensor:
        """``-Q + action_l2 * mean((pi / max_action)^2)`` per sample, reduced as TorchRL's losses reduce: by
        ``reduction``, weighted by the batch's priority weights when prioritised replay supplies them."""
        per_sample = -q + self.action_l2 * (action / self.action_scale).pow(2).mean(-1)
        weights = self._maybe_get_priority_weight(tensordict)
        return self._reduce_loss(per_sample, tensordict=tensordict, weights=weights)

    def _actor_result(self, q: torch.Tensor, action: torch.Tensor, tensordict: TensorDictBase):
        loss = self._actor_objective(q, action, tensordict)
        return loss, {"action_penalty": self.action_penalty(action).detach(), "q_pi": q.detach().mean()}


class GoalDDPGLoss(_GoalLossMixin, DDPGLoss):
    """DDPG with a target actor, clipped targets and the action l2 penalty.

    Args:
        actor_network: deterministic actor writing ``"action"``.
        value_network: critic writing ``"state_action_value"``.

    Keyword Args:
        gamma: discount. Defaults to 0.98.
        action_l2: coefficient of the penalty on ``action / max_action``. Defaults to 0.1.
        max_action: the actor's output bound. Defaults to 1.
        clip_target: clip targets to ``[-1 / (1 - gamma), 0]``. Defaults to ``True``.
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"``, for both losses, as TorchRL's.
        use_prioritized_weights: weight both losses by the batch's ``"priority_weight"`` (TorchRL's
            prioritised replay writes it); ``"auto"`` (default) does so when the entry is present.
        direct: compute :meth:`critic_loss` and :meth:`actor_loss` by calling the networks' wrapped modules on
            the batch's tensors, with the target and detached parameters put in place by :class:`ParamSlots`,
            rather than through TorchRL's generic path (tensordict copies, ``to_module`` swaps, the value
            estimator's ``step_mdp``). The same numbers (``tests/agent/test_loss.py`` checks them bit for bit
            over 320 optimisation steps, 8 target updates) at a fraction of the overhead (docs/RESULTS.md,
            "Speed"). Used when both networks are plain single-output ``TensorDictModule`` s and the
            estimator is the clipped TD(0) one; otherwise, or with ``direct=False``, TorchRL's
            :meth:`loss_value` / :meth:`loss_actor` run. Defaults to ``True``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_mega.agent import make_actor_critic
        >>> actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
        >>> loss = GoalDDPGLoss(actor, critic, gamma=0.9)
        >>> B = 4
        >>> td = TensorDict({"observation": torch.randn(B, 3), "desired_goal": torch.randn(B, 2),
        ...     "action": torch.rand(B, 2), "next": {"observation": torch.randn(B, 3),
        ...     "desired_goal": torch.randn(B, 2), "reward": -torch.ones(B, 1),
        ...     "done": torch.zeros(B, 1, dtype=torch.bool),
        ...     "terminated": torch.zeros(B, 1, dtype=torch.bool)}}, [B])
        >>> critic_loss, info = loss.critic_loss(td)
        >>> bool((info["target_value"] >= -10).all() and (info["target_value"] <= 0).all())
        True
    """

    def __init__(
        self,
        actor_network,
        value_network,
        *,
        gamma: float = 0.98,
        action_l2: float = 0.1,
        max_action: float = 1.0,
        clip_target: bool = True,
        reduction: str | None = None,
        use_prioritized_weights: str | bool = "auto",
        direct: bool = True,
    ) -> None:
        super().__init__(
            actor_network,
            value_network,
            delay_actor=True,
            delay_value=True,
            loss_function="l2",
            reduction=reduction,
            use_prioritized_weights=use_prioritized_weights,
        )
        self._setup_goal_loss(gamma, action_l2, max_action, clip_target)
        self.direct = bool(direct)
        if _plain(self.actor_network) and _plain(self.value_network):
            self._actor_slots = ParamSlots(
                self.actor_network, list(self.actor_network_params.keys(True, True))
            )
            self._critic_slots = ParamSlots(
                self.value_network, list(self.value_network_params.keys(True, True))
            )
        else:
            self._actor_slots = self._critic_slots = None

    def _estimator_value_network(self):
        return self.actor_critic

    def _direct_ok(self) -> bool:
        estimator = self._value_estimator
        return (
            self.direct
            and self._actor_slots is not None
            and type(estimator) is ClippedTD0Estimator
            and not estimator.average_rewards
            # the trained parameters are used where the modules hold them, without a swap
            and self._actor_slots.holds(self.actor_network_params)
            and self._critic_slots.holds(self.value_network_params)
        )

    def _direct_batch(self, tensordict: TensorDictBase) -> bool:
        # n-step batches (a gamma per sample) take TorchRL's path
        return (
            self._direct_ok() and self._value_estimator.tensor_keys.steps_to_next_obs not in tensordict.keys()
        )

    def critic_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        if not self._direct_batch(tensordict):
            return self.loss_value(tensordict)
        actor, critic = self.actor_network, self.value_network
        pred = critic.module(*(tensordict.get(k).detach() for k in critic.in_keys)).squeeze(-1)
        with torch.no_grad():
            nxt = tensordict.get("next")
            with self._actor_slots.swapped(self.target_actor_network_params):
                next_action = actor.module(*(nxt.get(k) for k in actor.in_keys))
            with self._critic_slots.swapped(self.target_value_network_params):
                next_value = critic.module(*self._critic_inputs(nxt, next_action))
            target = self._td0_target(nxt, next_value).squeeze(-1)
        return self._value_objective(pred, target, tensordict)

    def _critic_inputs(self, source: TensorDictBase, action: torch.Tensor) -> list[torch.Tensor]:
        """The critic's inputs: ``action`` at the actor's output key, the rest from ``source``, detached."""
        action_key = self.actor_network.out_keys[0]
        return [action if k == action_key else source.get(k).detach() for k in self.value_network.in_keys]

    def _td0_target(self, nxt: TensorDictBase, next_value: torch.Tensor) -> torch.Tensor:
        """The clipped TD(0) target as :class:`ClippedTD0Estimator` computes it, operation for operation."""
        estimator, keys = self._value_estimator, self._value_estimator.tensor_keys
        reward = nxt.get(keys.reward)
        if estimator.gamma.device != reward.device:
            estimator.gamma = estimator.gamma.to(reward.device)
        terminated = nxt.get(keys.terminated, None)
        if terminated is None:
            terminated = nxt.get(keys.done)
        if not next_value.shape == reward.shape == terminated.shape:
            raise RuntimeError(
                f"TD(0) target: next value {tuple(next_value.shape)}, reward {tuple(reward.shape)} and "
                f"terminated {tuple(terminated.shape)} must have the same shape (rewards and flags [..., 1])"
            )
        return estimator.clip(reward + estimator.gamma * (~terminated).int() * next_value)

    def _value_objective(
        self, pred: torch.Tensor, target: torch.Tensor, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor, dict]:
        """What TorchRL's ``DDPGLoss.loss_value`` does with the prediction and target: the l2 loss, the
        squared TD error written to the batch's priority key (for prioritised replay), reduction by weight."""
        td_error = (pred - target).pow(2).detach()
        if tensordict.device is not None:
            td_error = td_error.to(tensordict.device)
        tensordict.set(self.tensor_keys.priority, td_error, inplace=True)
        metadata = {
            "td_error": td_error,
            "pred_value": pred.detach(),
            "target_value": target,
            "target_value_max": target.max(),
            "pred_value_max": pred.detach().max(),
        }
        weights = self._maybe_get_priority_weight(tensordict)
        loss = self._reduce_loss(
            F.mse_loss(pred, target, reduction="none"), tensordict=tensordict, weights=weights
        )
        return loss, metadata

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        if not self._direct_ok():
            return self.loss_actor(tensordict)
        action = self.actor_network.module(*(tensordict.get(k).detach() for k in self.actor_network.in_keys))
        with self._critic_slots.swapped(self._cached_detached_value_params):
            q = self.value_network.module(*self._critic_inputs(tensordict, action)).squeeze(-1)
        return self._actor_result(q, action, tensordict)

    def loss_actor(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        td = tensordict.select(*self.actor_in_keys, *self.value_exclusive_keys, strict=False).detach()
        with self.actor_network_params.to_module(self.actor_network):
            td = self.actor_network(td)
        with self._cached_detached_value_params.to_module(self.value_network):
            td = self.value_network(td)
        q = td.get(self.tensor_keys.state_action_value).squeeze(-1)
        return self._actor_result(q, td.get(self.actor_network.out_keys[0]), tensordict)


TD3_CONVENTIONS = ("reference", "torchrl")


class GoalTD3Loss(_GoalLossMixin, TD3Loss):
    """TD3 with clipped targets and the action l2 penalty (policy delay is the optimiser's job).

    Its losses run through TorchRL's ``TD3Loss`` code (the two critics vmapped, target smoothing noise);
    :class:`GoalDDPGLoss`'s direct path is not implemented for it. Two conventions:

    - ``"reference"`` (default, the paper's code): the target action is the *online* actor's at ``s'`` plus
      clipped noise (there is no target actor), and the actor minimises ``-min(Q1, Q2)``;
    - ``"torchrl"`` (Fujimoto et al., TorchRL's ``TD3Loss``): a target actor gives the target action, and the
      actor minimises ``-Q1``.

    Keyword Args:
        gamma, action_l2, max_action, clip_target, reduction, use_prioritized_weights: as
            :class:`GoalDDPGLoss`.
        policy_noise: std of the target policy smoothing noise, in units of ``max_action``. Defaults to 0.1.
        noise_clip: its clip, in units of ``max_action``. Defaults to 0.3.
        convention: ``"reference"`` or ``"torchrl"`` (above). Defaults to ``"reference"``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_mega.agent import make_actor_critic
        >>> actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
        >>> loss = GoalTD3Loss(actor, critic)
        >>> "target_actor_network_params" in dict(loss.named_children())  # the online actor gives a'
        False
        >>> torchrl = GoalTD3Loss(actor, critic, convention="torchrl")
        >>> "target_actor_network_params" in dict(torchrl.named_children())
        True
    """

    def __init__(
        self,
        actor_network,
        qvalue_network,
        *,
        gamma: float = 0.98,
        action_l2: float = 0.1,
        max_action: float = 1.0,
        clip_target: bool = True,
        policy_noise: float = 0.1,
        noise_clip: float = 0.3,
        reduction: str | None = None,
        use_prioritized_weights: str | bool = "auto",
        convention: str = "reference",
    ) -> None:
        if convention not in TD3_CONVENTIONS:
            raise ValueError(f"convention must be one of {TD3_CONVENTIONS}, got {convention!r}")
        super().__init__(
            actor_network,
            qvalue_network,
            bounds=(-max_action, max_action),
            num_qvalue_nets=2,
            policy_noise=policy_noise * max_action,
            noise_clip=noise_clip * max_action,
            loss_function="l2",
            # without a target actor TorchRL's value loss takes the online actor's (detached) parameters
            delay_actor=convention == "torchrl",
            delay_qvalue=True,
            reduction=reduction,
            use_prioritized_weights=use_prioritized_weights,
        )
        self.convention = convention
        self._setup_goal_loss(gamma, action_l2, max_action, clip_target)

    def _estimator_value_network(self):
        return None  # TD3 writes the next value into the batch itself

    def critic_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        loss, meta = self.value_loss(tensordict)
        meta["pred_value"] = meta["pred_value"][0]
        return loss, meta

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        td = tensordict.select(*self.actor_network.in_keys, strict=False)
        with self.actor_network_params.to_module(self.actor_network):
            td = self.actor_network(td)
        action = td.get(self.actor_network.out_keys[0])
        q_td = td.select(*self.qvalue_network.in_keys, strict=False).expand(
            self.num_qvalue_nets, *td.batch_size
        )
        q = self._vmap_qvalue_network00(q_td, self._cached_detach_qvalue_network_params)
        q = q.get(self.tensor_keys.state_action_value).squeeze(-1)
        q = q.min(0)[0] if self.convention == "reference" else q[0]
        return self._actor_result(q, action, tensordict)
