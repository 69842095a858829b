"""Candidate-based goal selectors: MEGA and the paper's Diverse, Achieved and MinQ baselines.

All follow Algorithm 2's MEGA_SELECT with a different line (*): draw ``N`` candidates from the stored achieved
goals (per env), drop those the cutoff calls unachievable, then score what is left. OMEGA, GoalDisc and the
entropy-gain selector build on the same :class:`CandidateSelector` (``omega.py``, ``goal_disc.py``,
``entropy_gain.py``).
"""

from __future__ import annotations

import math
import warnings
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch
from tensordict import NestedKey
from torch import nn
from torchrl.data import ReplayBuffer

from torchrl_mega.density import DensityModel, KDEDensity, OnlineDensityModel
from torchrl_mega.keys import DEFAULT_KEYS, GoalKeys
from torchrl_mega.selection.base import GoalSelector
from torchrl_mega.selection.candidates import (
    flat_recent,
    next_achieved_key,
    num_stored,
    sample_candidates,
    sample_stored,
    sample_with_recent,
)
from torchrl_mega.selection.cutoff import QCutoff, pick_with_validity

__all__ = [
    "AchievedSelector",
    "CandidateSelector",
    "Candidates",
    "DiverseSelector",
    "MEGASelector",
    "MinQSelector",
    "QFunction",
    "ReplayDensity",
    "as_q_function",
    "masked_argmax",
    "masked_argmin",
    "masked_sample",
    "on_cadence",
]


QFunction = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def as_q_function(q: QFunction | nn.Module | None) -> QFunction | None:
    """A Q function ``(observation [M, obs], goal [M, G]) -> Q(s, g, pi(s, g)) [M, 1]``: ``q`` itself, or
    the ``q_value`` method of an object that has one (e.g. a
    :class:`~torchrl_mega.agent.GoalConditionedAgent`)."""
    if q is None:
        return None
    method = getattr(q, "q_value", None)
    if callable(method):
        return method
    if not callable(q):
        raise TypeError(
            f"expected a Q function (observation, goal) -> Q, or an object with q_value, got {q!r}"
        )
    return q


def q_function_device(q: QFunction | None, default: torch.device | str = "cpu") -> torch.device:
    """Where a Q function's inputs go: the device of the module it is bound to (or is), else ``default``."""
    owner = getattr(q, "__self__", q)
    return module_device(owner if isinstance(owner, nn.Module) else None, default)


def module_device(module: nn.Module | None, default: torch.device | str = "cpu") -> torch.device:
    """Device of a module's first parameter or buffer (``default`` when it has none)."""
    if module is not None:
        for t in module.parameters():
            return t.device
        for t in module.buffers():
            return t.device
    return torch.device(default)


def on_cadence(step: int, every: int) -> bool:
    """Whether 1-based ``step`` is on a cadence of ``every``: ``every``, ``2 * every``, ... (the reference's
    ``step % every == 0``, its modules counting their own calls from 1).

    Example:
        >>> [s for s in range(1, 12) if on_cadence(s, 5)]
        [5, 10]
    """
    return int(step) % int(every) == 0


# -- the density model paired with its refit cadence ------------------------------------------------------
class ReplayDensity(nn.Module):
    """A density model over stored goals together with how it is refitted from the buffer.

    The cadence belongs to the pairing of model and data (appendix C, "Density Modeling"): the KDE is refitted
    at every optimisation step on 10,000 stored achieved goals, the flow takes one Adam step on 1,000 samples
    every 2 optimisation steps, RND one SGD step on 256 samples every step. ``step`` counts the training
    loop's optimisation calls, which the reference makes every ``optimize_every`` env steps from the first
    env step, also during the warm-up before the agent's first update; a cadence ``k`` fires at calls ``k``,
    ``2k``, ... while the buffer holds data. At every ``entropy_every``-th call (the model fitted), the
    achieved-goal entropy in goal units is estimated (:meth:`estimate_entropy`, for logging; for RND it is
    the mean prediction error, not an entropy).

    The model (and the fit counter and last entropy) is in the ``state_dict``; the buffer is only referenced.

    Upkeep: the selector refits the model only when the training loop calls
    ``selector.optimization_step(step)`` (after every optimisation step). A model that has fallen far behind
    the buffer is stale: the buffer holds at least ``stale_growth`` (10) times as many goals as at the last
    fit, and at least ``stale_min_goals`` (1,000), while no refit is coming (no :meth:`maybe_fit` since that
    fit, or ``fit_every`` of them that did not fit: their steps never reach the cadence).
    :meth:`warn_if_stale`, called at every selection, then warns once, naming
    ``selector.optimization_step(step)``.

    Args:
        model: a :class:`~torchrl_mega.density.DensityModel`.
        replay: the replay buffer whose goals are modelled.

    Keyword Args:
        key: the stored entry modelled. Defaults to the layout's ``keys.next("achieved_goal")``.
        keys: the :class:`~torchrl_mega.keys.GoalKeys` layout ``key`` defaults from (default layout if None).
        fit_every: optimisation calls between fits (KDE 1, flow 2, RND 1).
        fit_samples: samples per fit (KDE 10,000, flow 1,000, RND 256), drawn uniformly with replacement.
        entropy_every: optimisation calls between entropy estimates (0: never). Defaults to 250.
        entropy_samples: samples of an entropy estimate. Defaults to 500.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): torch.randn(50, 2)}, [50]))
        >>> density = ReplayDensity(KDEDensity(), rb, fit_every=1, fit_samples=1000)
        >>> density.maybe_fit(step=1), density.log_prob(torch.zeros(3, 2)).shape
        (True, torch.Size([3]))
        >>> density.warn_if_stale()  # fitted on the 50 goals the buffer holds
        False
    """

    stale_growth: ClassVar[int] = 10  # the upkeep rule: see warn_if_stale
    stale_min_goals: ClassVar[int] = 1_000

    def __init__(
        self,
        model: DensityModel,
        replay: ReplayBuffer,
        *,
        key: NestedKey | None = None,
        keys: GoalKeys | None = None,
        fit_every: int = 1,
        fit_samples: int = 10_000,
        entropy_every: int = 250,
        entropy_samples: int = 500,
    ) -> None:
        super().__init__()
        if fit_every < 1 or fit_samples < 1:
            raise ValueError(f"fit_every and fit_samples must be positive, got {fit_every}, {fit_samples}")
        self.model = model
        self.replay = replay
        self.key = next_achieved_key(keys, key)
        self.fit_every = int(fit_every)
        self.fit_samples = int(fit_samples)
        self.entropy_every = int(entropy_every)
        self.entropy_samples = int(entropy_samples)
        self.register_buffer("fits", torch.zeros((), dtype=torch.long))
        self.register_buffer("entropy", torch.tensor(float("nan"), dtype=torch.float64))
        self.last_fit: dict[str, float] = {}
        # goals the last fit drew from (stored and extra): not state, so that older checkpoints still load;
        # None after a load until the next fit or staleness check
        self.fitted_on: int | None = None
        # maybe_fit calls since the last fit that did not fit (None: none since it), for warn_if_stale
        self._calls_since_fit: int | None = None
        self._warned_stale = False

    @property
    def device(self) -> torch.device:
        return module_device(self.model)

    @property
    def fitted(self) -> bool:
        return bool(self.model.fitted)

    def maybe_fit(self, step: int) -> bool:
        """Refits if ``step`` is on the cadence and the buffer holds data; returns whether it did. Then, on
        the entropy cadence, estimates the entropy.

        ``step`` counts optimisation calls from 1; a cadence ``k`` fires at calls ``k``, ``2k``, ... (the
        reference's ``step % k == 0``).
        """
        fitted = on_cadence(step, self.fit_every) and num_stored(self.replay) > 0
        if fitted:
            self.fit()
        else:
            self._calls_since_fit = (self._calls_since_fit or 0) + 1
        if self.entropy_every > 0 and on_cadence(step, self.entropy_every) and self.fitted:
            self.entropy.fill_(float(self.estimate_entropy()))
        return fitted

    def fit(self, extra: torch.Tensor | None = None) -> dict[str, float]:
        """One fit on ``fit_samples`` fresh buffer samples (and the periodic entropy estimate).

        Args:
            extra: ``[M, G]`` goals not yet in the buffer that count as stored for this fit (the episodes
                that have just ended, at the forced fit before the first selection).
        """
        if extra is not None and extra.shape[0]:
            one_row = torch.tensor([extra.shape[0]], device=self.device)
            samples = sample_with_recent(
                self.replay, self.fit_samples, extra[None].to(self.device), one_row, self.key, self.device
            )[0]
        else:
            samples = sample_stored(self.replay, self.fit_samples, self.key, device=self.device)
        self.last_fit = self.model.fit(samples)
        self.fits += 1
        self.fitted_on = num_stored(self.replay) + (0 if extra is None else int(extra.shape[0]))
        self._calls_since_fit = None
        return self.last_fit

    def warn_if_stale(self) -> bool:
        """Warns once if the model is stale (see the class docstring); returns whether it is stale."""
        if not self.fitted:
            return False
        stored = num_stored(self.replay)
        if self.fitted_on is None:  # fitted elsewhere or loaded: count the growth from now
            self.fitted_on = stored
        calls = self._calls_since_fit
        no_refit_coming = calls is None or calls >= self.fit_every  # (else a refit is due within fit_every)
        stale = no_refit_coming and stored >= max(self.stale_growth * self.fitted_on, self.stale_min_goals)
        if stale and not self._warned_stale:
            self._warned_stale = True
            warnings.warn(
                f"the {type(self.model).__name__} density model was last fitted when the replay buffer held "
                f"{self.fitted_on} goals and it now holds {stored}: call selector.optimization_step(step) "
                f"after every optimisation step, step counting them (it refits the model when step is a "
                f"multiple of {self.fit_every}); until then the selector scores its candidates with this "
                "stale model",
                stacklevel=2,
            )
        return stale

    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        self.fitted_on = None  # the loaded model was fitted on another buffer's contents
        self._calls_since_fit = None
        super()._load_from_state_dict(*args, **kwargs)

    @torch.no_grad()
    def estimate_entropy(self, samples: torch.Tensor | None = None) -> torch.Tensor:
        """The achieved-goal entropy in goal units (what the reference logs, appendix Figure 11 middle).

        A KDE draws ``entropy_samples`` points from itself (a fitted point plus kernel noise) and evaluates
        ``-mean(log p(x)) + sum(log std)``: its log-density lives in the z-scored space, and the log-std term
        turns it into the entropy of the goals themselves, so that spreading the goals out raises it. Other
        models use fresh buffer samples (or ``samples``) with the same correction where they z-score; for RND
        it is the mean prediction error, not an entropy.
        """
        model = self.model
        if isinstance(model, KDEDensity):
            return model.entropy(num_samples=self.entropy_samples)
        if num_stored(self.replay):
            samples = sample_stored(self.replay, self.entropy_samples, self.key, device=self.device)
        elif samples is None:
            raise RuntimeError("no stored goals to estimate the entropy on")
        return model.entropy(samples[: self.entropy_samples])

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """The model's log-density of goals ``[..., G]`` (on the model's device)."""
        return self.model.log_prob(x.to(self.device))

    def normalization(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """``(mean, std)`` the model z-scores goals with, or ``None`` if it works on raw goals.

        OMEGA's desired-goal KDE is fitted with these statistics, so that its log-density and the
        achieved-goal model's live in the same space and their difference (the KL) is Jacobian free.
        """
        model = self.model
        if isinstance(model, KDEDensity):
            return (model.mean, model.std) if model.normalize and model.fitted else None
        if isinstance(model, OnlineDensityModel) and model.normalize:
            return model.input_stats.mean, model.input_stats.std
        return None

    def metrics(self) -> dict[str, float]:
        out = {"density_fits": float(self.fits)}
        if not math.isnan(float(self.entropy)):
            out["ag_entropy"] = float(self.entropy)
        for name, value in self.last_fit.items():
            if name == "loss":
                out["density_loss"] = float(value)
        return out


# -- choosing among valid candidates ----------------------------------------------------------------------
def masked_argmin(scores: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Index of the lowest score among the valid entries of each row (``[n, N] -> [n]``)."""
    return scores.masked_fill(~valid, math.inf).argmin(-1)


def masked_argmax(scores: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Index of the highest score among the valid entries of each row (``[n, N] -> [n]``)."""
    return scores.masked_fill(~valid, -math.inf).argmax(-1)


def masked_sample(log_weights: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """One index per row drawn with probability ``softmax(log_weights)`` restricted to the valid entries.

    Rows without a valid entry draw uniformly (the caller replaces those by the highest-Q candidate).

    Example:
        >>> import torch
        >>> valid = torch.tensor([[False, True, False]])
        >>> int(masked_sample(torch.zeros(1, 3), valid))
        1
    """
    logits = log_weights.masked_fill(~valid, -math.inf)
    logits = torch.where(valid.any(-1, keepdim=True), logits, torch.zeros_like(logits))
    probs = torch.softmax(logits.double(), -1)
    return torch.multinomial(probs, 1).squeeze(-1)


@dataclass
class Candidates:
    """Everything known about one batch of selections (``n`` resetting envs, ``N`` candidates each).

    ``extra`` holds selector-specific tensors (density, scores, discriminator outputs); after
    :meth:`CandidateSelector.select` the selector's ``last`` attribute holds this object (for tests, debugging
    and plots: it is not part of the state).
    """

    observation: torch.Tensor  # [n, obs]
    desired_goal: torch.Tensor  # [n, G], the env's goals
    achieved_goal: torch.Tensor  # [n, G], achieved at the first state
    goals: torch.Tensor  # [n, N, G]
    q: torch.Tensor | None  # [n, N]
    valid: torch.Tensor  # [n, N]
    extra_q: torch.Tensor | None = None  # [n, E] Q of the selector's extra goals (OMEGA: the env goal)
    extra: dict[str, torch.Tensor] = field(default_factory=dict)
    index: torch.Tensor | None = None  # [n] the chosen candidate
    chosen: torch.Tensor | None = None  # [n, G] the returned goals


class CandidateSelector(GoalSelector):
    """Base of the candidate selectors: sampling, the Q cutoff, "all invalid -> highest Q", bookkeeping.

    :meth:`select` draws ``num_candidates`` stored achieved goals per resetting env (uniformly over the stored
    goals and the goals of the episode that has just ended in that env, when the caller passes them, as
    :class:`~torchrl_mega.selection.GoalSelectionTransform` does); if a cutoff is set, it
    computes ``Q(s0, g, pi(s0, g))`` for all candidates of all envs in one batched call of the Q function
    and marks candidates below the cutoff invalid. Subclasses implement :meth:`_choose` (the line (*) of
    Algorithm 2), returning one index per env among the valid candidates; envs with no valid candidate take
    their highest-Q one (``all_invalid_rule = "highest_q"``) or draw one in proportion to ``|Q|``
    (``"sample_abs_q"``, the sampling baselines). Before any episode has ended (empty pool) the env's own goal
    is returned. An unfitted density model is fitted once before the first selection.

    :meth:`optimization_step` refits the density model on its cadence; :meth:`episode_end` feeds the cutoff.
    The Q function and the buffer are referenced, not owned: the selector's ``state_dict`` holds only its own
    state (density model, cutoff, and what subclasses add). The selector never reaches into an agent: it is
    handed ``Q(s, g, pi(s, g))`` as a function (what the cutoff and MinQ need; the cutoff gets gamma and the
    horizon itself).

    A new selector is a subclass with a ``_choose``, e.g. the valid candidate nearest the env's goal:

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> class Nearest(CandidateSelector):
        ...     def _choose(self, ctx):
        ...         distance = (ctx.goals - ctx.desired_goal[:, None]).norm(dim=-1)
        ...         return masked_argmin(distance, ctx.valid)
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): torch.arange(20.0).reshape(10, 2)}, [10]))
        >>> start = torch.zeros(1, 2)
        >>> Nearest(rb, num_candidates=500).select(start, torch.full((1, 2), 7.2), start)
        tensor([[6., 7.]])
        >>> from torchrl_mega.keys import GoalKeys  # a renamed layout: candidates follow keys=
        >>> Nearest(rb, keys=GoalKeys(achieved_goal=("goals", "achieved"))).candidate_key
        ('next', 'goals', 'achieved')

    Args:
        replay: the replay buffer (candidates are its stored ``("next", "achieved_goal")``).
        q_function: ``(observation [M, obs], goal [M, G]) -> Q(s, g, pi(s, g)) [M, 1]`` on raw inputs, e.g.
            ``agent.q_value``; an object with a ``q_value`` method (a
            :class:`~torchrl_mega.agent.GoalConditionedAgent`) is taken as that method. ``None`` for a
            selector that needs no Q-values (no cutoff, not MinQ).

    Keyword Args:
        agent: an alias of ``q_function`` (an object with ``q_value``), for callers that pass it by name.
        density: a :class:`ReplayDensity` (MEGA, OMEGA, Diverse, entropy gain).
        cutoff: a :class:`QCutoff`, or ``None`` to use every candidate (appendix D.4's ablation).
        num_candidates: ``N``. Defaults to 100.
        candidate_key: the stored entry candidates come from. Defaults to the layout's
            ``keys.next("achieved_goal")``.
        keys: the :class:`~torchrl_mega.keys.GoalKeys` layout the stored keys default from (the default
            layout if None); an explicit ``candidate_key`` (or a subclass's ``*_key``) wins over it.
    """

    uses_q: ClassVar[bool] = False  # needs Q-values even without a cutoff (MinQ)
    needs_density: ClassVar[bool] = False
    # when every candidate of an env is invalid (cutoff.pick_with_validity): argmin selectors take the
    # highest Q, sampling selectors (Diverse, Achieved) sample in proportion to |Q|
    all_invalid_rule: ClassVar[str] = "highest_q"

    def __init__(
        self,
        replay: ReplayBuffer,
        q_function: QFunction | nn.Module | None = None,
        *,
        agent: nn.Module | None = None,
        density: ReplayDensity | None = None,
        cutoff: QCutoff | None = None,
        num_candidates: int = 100,
        candidate_key: NestedKey | None = None,
        keys: GoalKeys | None = None,
    ) -> None:
        super().__init__()
        if num_candidates < 1:
            raise ValueError(f"num_candidates must be positive, got {num_candidates}")
        if self.needs_density and density is None:
            raise ValueError(f"{type(self).__name__} needs a density model (density=ReplayDensity(...))")
        if q_function is not None and agent is not None:
            raise TypeError("pass the Q function once: q_function= or agent=, not both")
        q_function = as_q_function(q_function if q_function is not None else agent)
        if (cutoff is not None or self.uses_q) and q_function is None:
            raise ValueError(
                f"{type(self).__name__} with Q-values (cutoff or MinQ) needs q_function= (e.g. agent.q_value)"
            )
        self.replay = replay
        self.__dict__["q_function"] = q_function  # referenced: its state is the agent's checkpoint
        self.density = density
        self.cutoff = cutoff
        self.num_candidates = int(num_candidates)
        self.keys = keys or DEFAULT_KEYS  # subclasses resolve their stored keys against it
        self.candidate_key = next_achieved_key(keys, candidate_key)
        self.last: Candidates | None = None
        self._sums: dict[str, float] = defaultdict(float)

    # -- interface -------------------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        if self.density is not None:
            return self.density.device
        return q_function_device(self.__dict__["q_function"])

    @torch.no_grad()
    def select(
        self,
        observation: torch.Tensor,
        desired_goal: torch.Tensor,
        achieved_goal: torch.Tensor,
        *,
        recent: torch.Tensor | None = None,
        recent_lengths: torch.Tensor | None = None,
    ) -> torch.Tensor:
        n = observation.shape[0]
        empty = num_stored(self.replay) == 0
        has_recent = recent is not None and recent_lengths is not None and recent.shape[1] > 0
        if has_recent and empty and not bool((recent_lengths > 0).all()):
            has_recent = False  # some env has no pool at all: the env-goal fallback below, for all
        if n == 0 or (empty and not has_recent):
            self._sums["env_goal_fallbacks"] += n
            return desired_goal
        device = self.device
        observation = observation.to(device)
        desired_goal = desired_goal.to(device)
        if has_recent:
            recent, recent_lengths = recent.to(device), recent_lengths.to(device)
        else:
            recent = recent_lengths = None
        if self.density is not None and not self.density.fitted:
            # The reference fits the density model once before the very first selection, so MEGA never
            # picks uniformly for want of a fit; the goals of the episodes that just ended count as stored.
            # Gradients on: selection runs under no_grad (here and in collectors), a flow or RND fit trains.
            just_ended = flat_recent(recent, recent_lengths) if has_recent else None
            with torch.enable_grad():
                self.density.fit(extra=just_ended)
        elif self.density is not None:
            self.density.warn_if_stale()  # no optimization_step calls: the model would stay as first fitted
        goals = sample_candidates(
            self.replay,
            n,
            self.num_candidates,
            self.candidate_key,
            device=device,
            recent=recent,
            recent_lengths=recent_lengths,
        )
        q = extra_q = None
        if self.cutoff is not None or self.uses_q:
            extra = self._extra_goals(desired_goal)
            q, extra_q = self._q_values(observation, goals, extra)
        if self.cutoff is not None:
            self.cutoff.update(q)  # this round's check, then the episodes that just ended join the window
            valid = self.cutoff.valid(q)
        else:
            valid = torch.ones(goals.shape[:2], dtype=torch.bool, device=device)
        ctx = Candidates(observation, desired_goal, achieved_goal.to(device), goals, q, valid, extra_q)
        choice = self._choose(ctx)
        index, none_valid = pick_with_validity(choice, valid, q, self.all_invalid_rule)
        ctx.index = index
        ctx.chosen = goals[torch.arange(n, device=device), index]
        ctx.chosen = self._finalize(ctx)
        self.last = ctx
        self._bookkeeping(ctx, none_valid)
        return ctx.chosen

    def optimization_step(self, step: int) -> None:
        if self.density is not None:
            self.density.maybe_fit(step)

    def episode_end(
        self,
        intrinsic_success: torch.Tensor,
        start_observation: torch.Tensor | None = None,
        behavioural_goal: torch.Tensor | None = None,
    ) -> None:
        if self.cutoff is not None:
            self.cutoff.record(intrinsic_success)

    def metrics(self) -> dict[str, float]:
        """Means since the last call (goal log-density, validity, Q of the chosen goals) and current state."""
        out: dict[str, float] = {}
        if self.cutoff is not None:
            out.update(self.cutoff.metrics())
        if self.density is not None:
            out.update(self.density.metrics())
        sums, self._sums = self._sums, defaultdict(float)
        rows = sums.get("rows", 0.0)
        if rows:
            out["candidate_valid_fraction"] = sums["valid"] / rows
            out["all_invalid_fraction"] = sums["all_invalid"] / rows
            for name in ("goal_log_density", "goal_q", *self._mean_metrics):
                if sums.get(f"{name}_rows"):
                    out[name] = sums[name] / sums[f"{name}_rows"]
        if sums.get("env_goal_fallbacks"):
            out["env_goal_fallbacks"] = sums["env_goal_fallbacks"]
        return out

    # -- hooks for subclasses --------------------------------------------------------------------------
    _mean_metrics: ClassVar[tuple[str, ...]] = ()

    def _choose(self, ctx: Candidates) -> torch.Tensor:
        """Index ``[n]`` of the chosen candidate of each env, among the valid ones (line (*))."""
        raise NotImplementedError

    def _extra_goals(self, desired_goal: torch.Tensor) -> torch.Tensor | None:
        """Goals ``[n, E, G]`` whose Q-values are computed in the same batch as the candidates'."""
        return None

    def _finalize(self, ctx: Candidates) -> torch.Tensor:
        """The returned goals ``[n, G]`` (OMEGA replaces some by the env's goal)."""
        return ctx.chosen

    def _mean(self, name: str, values: torch.Tensor) -> None:
        self._sums[name] += float(values.sum())
        self._sums[f"{name}_rows"] += values.numel()

    # -- internals -------------------------------------------------------------------------------------
    def _q_values(
        self, observation: torch.Tensor, goals: torch.Tensor, extra: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        q_function = self.__dict__["q_function"]
        n, num = goals.shape[:2]
        all_goals = goals if extra is None else torch.cat([goals, extra.to(goals)], 1)
        width = all_goals.shape[1]
        obs = observation.unsqueeze(1).expand(n, width, observation.shape[-1])
        q_device = q_function_device(q_function)
        q = q_function(obs.reshape(n * width, -1).to(q_device), all_goals.reshape(n * width, -1).to(q_device))
        q = q.reshape(n, width).to(self.device)
        return q[:, :num], (None if extra is None else q[:, num:])

    def _candidate_log_density(self, ctx: Candidates) -> torch.Tensor | None:
        if self.density is None or not self.density.fitted:
            return None
        if "log_density" not in ctx.extra:
            ctx.extra["log_density"] = self.density.log_prob(ctx.goals)
        return ctx.extra["log_density"]

    def _bookkeeping(self, ctx: Candidates, none_valid: torch.Tensor) -> None:
        n = ctx.goals.shape[0]
        self._sums["rows"] += n
        self._sums["valid"] += float(ctx.valid.float().mean(-1).sum())
        self._sums["all_invalid"] += float(none_valid.float().sum())
        if self.density is not None and self.density.fitted:
            self._mean("goal_log_density", self.density.log_prob(ctx.chosen))
        if ctx.q is not None:
            self._mean("goal_q", ctx.q.gather(1, ctx.index[:, None]).squeeze(1))

    def extra_repr(self) -> str:
        return f"num_candidates={self.num_candidates}, cutoff={self.cutoff is not None}"


class MEGASelector(CandidateSelector):
    """MEGA (Algorithm 2): the valid candidate of lowest density under the achieved-goal model.

    The density model is fitted once before the very first selection (as the reference), so the pick is
    never uniform for want of a fit. If no candidate is valid, the one of highest Q is taken.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> _ = torch.manual_seed(0)
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
        >>> ag = torch.cat([torch.zeros(950, 2), torch.full((50, 2), 5.0)])  # 5% of the goals are rare
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): ag + 0.01 * torch.randn(1000, 2)}, [1000]))
        >>> selector = MEGASelector(rb, density=ReplayDensity(KDEDensity(), rb), num_candidates=100)
        >>> selector.optimization_step(1)
        >>> goal = selector.select(torch.zeros(1, 2), torch.zeros(1, 2), torch.zeros(1, 2))
        >>> bool(goal[0, 0] > 4)
        True
    """

    needs_density = True

    def _choose(self, ctx: Candidates) -> torch.Tensor:
        log_density = self._candidate_log_density(ctx)
        if log_density is None:
            return masked_sample(torch.zeros_like(ctx.valid, dtype=torch.float32), ctx.valid)
        return masked_argmin(log_density, ctx.valid)


class DiverseSelector(CandidateSelector):
    """Diverse baseline: a valid candidate drawn with probability proportional to ``1 / p_ag`` (Skew-Fit with
    exponent -1, DISCERN's "diverse"). If no candidate is valid, one is drawn in proportion to ``|Q|`` (the
    reference samples in proportion to the absolute score, and scores an invalid candidate ``Q * -1e-8``).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): torch.randn(50, 2)}, [50]))
        >>> selector = DiverseSelector(rb, density=ReplayDensity(KDEDensity(), rb, fit_samples=500))
        >>> selector.optimization_step(1)
        >>> selector.select(torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(3, 2)).shape
        torch.Size([3, 2])
    """

    needs_density = True
    all_invalid_rule = "sample_abs_q"

    def _choose(self, ctx: Candidates) -> torch.Tensor:
        log_density = self._candidate_log_density(ctx)
        if log_density is None:
            return masked_sample(torch.zeros_like(ctx.valid, dtype=torch.float32), ctx.valid)
        return masked_sample(-log_density, ctx.valid)


class AchievedSelector(CandidateSelector):
    """Achieved baseline: a valid candidate drawn uniformly (RIG, DISCERN's naive strategy). If no candidate
    is valid, one is drawn in proportion to ``|Q|``, as the reference does.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): torch.randn(50, 2)}, [50]))
        >>> goal = AchievedSelector(rb).select(torch.zeros(1, 2), torch.zeros(1, 2), torch.zeros(1, 2))
        >>> bool((goal == rb[:]["next", "achieved_goal"]).all(-1).any())  # one of the stored goals
        True
    """

    all_invalid_rule = "sample_abs_q"

    def _choose(self, ctx: Candidates) -> torch.Tensor:
        return masked_sample(torch.zeros_like(ctx.valid, dtype=torch.float32), ctx.valid)


class MinQSelector(CandidateSelector):
    """MinQ baseline: the valid candidate of lowest ``Q(s0, g, pi(s0, g))`` (like DDLUS).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): torch.randn(50, 2)}, [50]))
        >>> from torchrl_mega.agent import GoalConditionedAgent, GoalDDPGLoss, make_actor_critic
        >>> actor, critic, norm = make_actor_critic(2, 2, 2, 1.0, hidden=(16,))
        >>> agent = GoalConditionedAgent(actor, critic, norm, GoalDDPGLoss(actor, critic))
        >>> selector = MinQSelector(rb, agent, cutoff=QCutoff(gamma=0.98, horizon=50))
        >>> selector.select(torch.zeros(2, 2), torch.zeros(2, 2), torch.zeros(2, 2)).shape
        torch.Size([2, 2])
    """

    uses_q = True

    def _choose(self, ctx: Candidates) -> torch.Tensor:
        assert ctx.q is not None
        return masked_argmin(ctx.q, ctx.valid)
