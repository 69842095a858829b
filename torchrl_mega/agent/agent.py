"""The optimisation side of the base agent: optimisers, gradient clipping, target updates, policy delay."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import SoftUpdate

from torchrl_mega.agent.exploration import EpsilonRandomModule
from torchrl_mega.agent.loss import GoalDDPGLoss, GoalTD3Loss
from torchrl_mega.agent.normalizer import NormalizerUpdate, ObsGoalNormalizer

UPDATE_ORDERS = ("sequential", "joint")


class NonFiniteLossError(RuntimeError):
    """A loss became NaN or infinite; raised before any parameter is touched by that step."""


class GoalConditionedAgent(nn.Module):
    """Owns a :class:`GoalDDPGLoss` / :class:`GoalTD3Loss` and performs the paper's optimisation step.

    One call of :meth:`update` is one optimisation step: critic step (Adam, gradient *value* clipping), actor
    step every ``policy_delay`` calls, and a Polyak update of the target networks every
    ``target_update_every`` calls (paper: tau 0.05 every 40 steps; TD3 doubles the interval).

    The order is the reference's (``update_order="sequential"``): critic loss, backward, clip, critic step;
    then the actor loss against the *updated* critic (its parameters frozen), backward, clip, actor step.
    ``"joint"`` computes both losses first and takes one backward, as TorchRL's sota DDPG does: the actor then
    trains against the critic of one step earlier (a close but different algorithm), for one autograd pass
    less (docs/RESULTS.md, "Speed", measures both).

    Args:
        actor, critic: the networks the loss was built from (the actor is the rollout policy).
        normalizer: the shared :class:`ObsGoalNormalizer` (saved with the agent).
        loss: the loss module.

    Keyword Args:
        lr: Adam learning rate of both networks. Defaults to 1e-3.
        grad_clip: gradient value clip, ``None`` for none. Defaults to 5.
        tau: Polyak coefficient. Defaults to 0.05.
        target_update_every: optimisation steps between target updates. Defaults to 40.
        policy_delay: critic steps per actor step (TD3: 2). Defaults to 1.
        fused: Adam's fused kernel (the numbers of Adam's default per-parameter loop within float rounding:
            ~1e-6 relative after 2,000 steps), else its multi-tensor ``foreach`` kernel (bit for bit the
            default's numbers, a little slower). Both beat the per-parameter loop on CPU and GPU
            (docs/RESULTS.md, "Speed"). Defaults to ``True``.
        compile: compute the losses through ``torch.compile`` (forward and backward; the optimiser steps stay
            eager). The first update compiles (13 to 40 s on CPU for a 2 x 256 DDPG, and it needs a C++
            compiler there), later ones run faster; numbers equal the eager ones within float rounding.
            Defaults to ``False``.
        compile_mode: ``torch.compile``'s ``mode`` (e.g. ``"reduce-overhead"`` for CUDA graphs on a GPU).
        update_order: ``"sequential"`` (the reference's, default) or ``"joint"`` (see above).
    """

    def __init__(
        self,
        actor: TensorDictModule,
        critic: TensorDictModule,
        normalizer: ObsGoalNormalizer,
        loss: GoalDDPGLoss | GoalTD3Loss,
        *,
        lr: float = 1e-3,
        grad_clip: float | None = 5.0,
        tau: float = 0.05,
        target_update_every: int = 40,
        policy_delay: int = 1,
        fused: bool = True,
        compile: bool = False,
        compile_mode: str | None = None,
        update_order: str = "sequential",
    ) -> None:
        super().__init__()
        if update_order not in UPDATE_ORDERS:
            raise ValueError(f"update_order must be one of {UPDATE_ORDERS}, got {update_order!r}")
        self.update_order = update_order
        self.actor = actor
        self.loss = loss
        self.normalizer = normalizer
        self.__dict__["critic"] = critic  # its trained parameters live in the loss (TD3 keeps two copies)
        self.grad_clip = grad_clip
        self.target_update_every = int(target_update_every)
        self.policy_delay = int(policy_delay)
        self.actor_params = list(loss.actor_network_params.values(True, True))
        self.critic_params = list(self._critic_params().values(True, True))
        impl = {"fused": True} if fused else {"foreach": True}
        self.actor_optim = torch.optim.Adam(self.actor_params, lr=lr, **impl)
        self.critic_optim = torch.optim.Adam(self.critic_params, lr=lr, **impl)
        self.target_updater = SoftUpdate(loss, tau=tau)
        # (not "self.compile": that would hide nn.Module.compile)
        self.compile_losses, self.compile_mode = bool(compile), compile_mode
        self.__dict__["_compiled"] = {}  # made at the first update; never part of the agent's state
        self.register_buffer("optim_steps", torch.zeros((), dtype=torch.long))  # saved with the agent
        self._steps = 0  # its host copy: the cadences read it, so no step waits for the device

    def _critic_params(self) -> TensorDictBase:
        if isinstance(self.loss, GoalTD3Loss):
            return self.loss.qvalue_network_params
        return self.loss.value_network_params

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One optimisation step on a (relabeled) batch; returns detached scalar metrics.

        Raises:
            NonFiniteLossError: if a loss is NaN or infinite (that network's step is not applied; in the
                sequential order a non-finite actor loss comes after the critic's step was applied).
        """
        step = self._steps
        update_actor = step % self.policy_delay == 0
        if self.update_order == "joint":
            critic_loss, info, actor_loss, actor_info = self._joint_step(batch, update_actor, step)
        else:
            critic_loss, info = self._loss("critic", batch)
            self._check_finite(step, critic_loss)
            self._step_with(self.critic_optim, self.critic_params, critic_loss)
            actor_loss = actor_info = None
            if update_actor:  # against the critic just updated: its detached parameters share its storage
                actor_loss, actor_info = self._loss("actor", batch)
                self._check_finite(step, critic_loss, actor_loss, critic_applied=True)
                self._step_with(self.actor_optim, self.actor_params, actor_loss)
        self.optim_steps += 1
        self._steps += 1
        if self._steps % self.target_update_every == 0:
            self.target_updater.step()
        metrics = {
            "loss_critic": critic_loss.detach(),
            "q_pred": info["pred_value"].detach().mean(),
            "q_target": info["target_value"].detach().mean(),
        }
        if actor_info is not None:
            metrics["loss_actor"] = actor_loss.detach()
            metrics["action_penalty"] = actor_info["action_penalty"]
        return TensorDict(metrics, [])

    def _step_with(
        self, optim: torch.optim.Optimizer, params: list[torch.Tensor], loss: torch.Tensor
    ) -> None:
        optim.zero_grad(set_to_none=True)
        loss.backward()
        if self.grad_clip is not None:
            torch.nn.utils.clip_grad_value_(params, self.grad_clip, foreach=True)
        optim.step()

    def _joint_step(self, batch: TensorDictBase, update_actor: bool, step: int):
        critic_loss, info = self._loss("critic", batch)
        actor_loss, actor_info = self._loss("actor", batch) if update_actor else (None, None)
        self._check_finite(step, critic_loss, actor_loss)
        # One backward for both: the actor loss reads the critic through detached parameters, so stepping the
        # critic first would invalidate the actor's graph; neither loss sends gradient into the other network.
        self.critic_optim.zero_grad(set_to_none=True)
        self.actor_optim.zero_grad(set_to_none=True)
        (critic_loss if actor_loss is None else critic_loss + actor_loss).backward()
        if self.grad_clip is not None:
            clipped = self.critic_params if actor_loss is None else self.critic_params + self.actor_params
            torch.nn.utils.clip_grad_value_(clipped, self.grad_clip, foreach=True)
        self.critic_optim.step()
        if actor_loss is not None:
            self.actor_optim.step()
        return critic_loss, info, actor_loss, actor_info

    @staticmethod
    def _check_finite(
        step: int,
        critic_loss: torch.Tensor,
        actor_loss: torch.Tensor | None = None,
        critic_applied: bool = False,
    ) -> None:
        losses = (
            critic_loss.detach() if actor_loss is None else torch.stack([critic_loss, actor_loss]).detach()
        )
        if bool(torch.isfinite(losses).all()):  # a host sync; nothing of this check's losses is applied yet
            return
        applied = (
            "the critic's step was applied, the actor's was not"
            if critic_applied
            else "the step was not applied"
        )
        raise NonFiniteLossError(
            f"non-finite loss at optimisation step {step} (critic {critic_loss.item():.4g}"
            + ("" if actor_loss is None else f", actor {actor_loss.item():.4g}")
            + f"; {applied})"
        )

    def _loss(self, which: str, batch: TensorDictBase):
        fn = self.loss.critic_loss if which == "critic" else self.loss.actor_loss
        if not self.compile_losses:
            return fn(batch)
        compiled = self.__dict__["_compiled"]
        if which not in compiled:
            compiled[which] = torch.compile(fn, mode=self.compile_mode)
        return compiled[which](batch)

    def __getstate__(self) -> dict[str, Any]:
        # the compiled functions are bound to this instance: a copy (deepcopy, pickle) compiles its own
        state = self.__dict__.copy()
        state["_compiled"] = {}
        return state

    def exploration_policy(
        self, action_spec, *, noise: float = 0.1, eps: float = 0.1, update_normalizer: bool = True
    ) -> TensorDictSequential:
        """Actor + Gaussian noise (``noise * max_action``) + epsilon-random actions, for collection.

        With ``update_normalizer`` (default) a :class:`~torchrl_mega.agent.NormalizerUpdate` comes first: the
        states the policy acts on update the normaliser before the actor normalises them, as the
        reference's policy does."""
        max_action = self.loss.action_scale
        modules: list[nn.Module] = []
        if update_normalizer:
            modules.append(NormalizerUpdate(self.normalizer, self.actor.in_keys))
        modules.append(self.actor)
        if noise > 0:
            modules.append(
                AdditiveGaussianModule(
                    action_spec, sigma_init=noise, sigma_end=noise, std=max_action, annealing_num_steps=1
                )
            )
        modules.append(EpsilonRandomModule(action_spec, eps=eps))
        return TensorDictSequential(*modules)

    @torch.no_grad()
    def q_value(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """``Q(s, g, pi(s, g))`` with the trained critic (first critic for TD3), shape ``[..., 1]``."""
        td = TensorDict(
            {self.actor.in_keys[0]: observation, self.actor.in_keys[1]: goal},
            batch_size=observation.shape[:-1],
        )
        td = self.actor(td)
        params = self._critic_params()
        if isinstance(self.loss, GoalTD3Loss):
            params = params[0]
        critic = self.__dict__["critic"]
        with params.to_module(critic):
            td = critic(td)
        return td.get(critic.out_keys[0])

    # -- state ---------------------------------------------------------------------------------------------
    def state_dict(self, *args, **kwargs) -> dict[str, Any]:  # type: ignore[override]
        return {
            "modules": super().state_dict(*args, **kwargs),
            "actor_optim": self.actor_optim.state_dict(),
            "critic_optim": self.critic_optim.state_dict(),
        }

    def load_state_dict(self, state_dict: dict[str, Any], strict: bool = True):  # type: ignore[override]
        result = super().load_state_dict(state_dict["modules"], strict=strict)
        self._steps = int(self.optim_steps)
        for optim, key in ((self.actor_optim, "actor_optim"), (self.critic_optim, "critic_optim")):
            # a saved state brings its kernel choice along: keep this agent's
            impl = {k: optim.param_groups[0][k] for k in ("foreach", "fused")}
            optim.load_state_dict(state_dict[key])
            for group in optim.param_groups:
                group.update(impl)
                for p in group["params"] if impl["fused"] else ():
                    state = optim.state.get(p, {})
                    if "step" in state:  # the fused kernel reads its step count on the parameters' device
                        state["step"] = torch.as_tensor(state["step"], dtype=torch.float32, device=p.device)
        return result
