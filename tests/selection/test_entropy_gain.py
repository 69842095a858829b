"""EntropyGainSelector (appendix D.3): scores against an independent scikit-learn computation, fallbacks,
cadence, state."""

import numpy as np
import pytest
import torch

from torchrl_mega.density import KDEDensity
from torchrl_mega.selection import EntropyGainSelector, QCutoff, ReplayDensity
from torchrl_mega.selection.candidates import sample_stored

from .conftest import make_replay


def make(replay, agent=None, cutoff=False, every=50):
    return EntropyGainSelector(
        replay,
        agent,
        density=ReplayDensity(KDEDensity(), replay, fit_samples=2000),
        cutoff=QCutoff(0.98, 50) if cutoff else None,
        num_candidates=20,
        conditional_fit_every=every,
        conditional_samples=2000,
    )


def log_density(kde: KDEDensity, x: torch.Tensor) -> np.ndarray:
    """Brute-force float64 Gaussian KDE log-density of raw points ``x`` under a fitted KDEDensity's sample."""
    s = kde.samples.double().numpy()
    z = ((x.double() - kde.mean.double()) / kde.std.double()).numpy().reshape(-1, s.shape[1])
    h = kde.bandwidth
    logits = -((z[:, None, :] - s[None]) ** 2).sum(-1) / (2 * h * h)
    top = logits.max(1, keepdims=True)
    lse = top[:, 0] + np.log(np.exp(logits - top).sum(1))
    out = lse - np.log(s.shape[0]) - 0.5 * s.shape[1] * np.log(2 * np.pi * h * h)
    return out.reshape(x.shape[:-1])


@pytest.fixture(scope="module")
def hindsight_replay(pointmaze_replay, reward_fn):
    """PointMaze transitions whose behavioural goal is their episode's last achieved goal, so that
    behavioural goals lie among the achieved goals as in a MEGA run."""
    data = pointmaze_replay[:].exclude("index")
    last = data["next", "achieved_goal"][torch.arange(data.shape[0]) + data["episode_steps_left"].squeeze(-1)]
    data["desired_goal"] = last.clone()
    data["next", "desired_goal"] = last.clone()
    replay = make_replay(reward_fn)
    replay.extend(data.reshape(-1))
    return replay


def starts(replay, n):
    data = replay[:]
    first = (data["episode_step"].squeeze(-1) == 0).nonzero().squeeze(-1)[:n]
    return data["observation"][first], data["env_goal"][first], data["achieved_goal"][first]


def test_scores_match_an_independent_computation(hindsight_replay, agent):
    replay = hindsight_replay
    selector = make(replay, agent, cutoff=True)
    selector.optimization_step(1)  # achieved-goal KDE and the two conditional KDEs (the first step fits all)
    assert selector.conditional_fitted
    obs, env_goal, ag = starts(replay, 2)
    goals = selector.select(obs, env_goal, ag)
    ctx = selector.last
    achieved, score = ctx.extra["achieved"], ctx.extra["score"]
    n, num, k, g = achieved.shape
    assert (n, num, k, g) == (2, 20, 10, 2)
    assert torch.equal(achieved[:, :, 0], ctx.goals)  # one of the K is the candidate itself
    # q(g'|g) = p(g, g') / p_bg(g), normalised over the K
    pairs = torch.cat([ctx.goals.unsqueeze(2).expand_as(achieved), achieved], -1)
    log_q = (
        log_density(selector.joint_density, pairs)
        - log_density(selector.behavioural_density, ctx.goals)[..., None]
    )
    q = np.exp(log_q - log_q.max(-1, keepdims=True))
    q /= q.sum(-1, keepdims=True)
    np.testing.assert_allclose(ctx.extra["conditional"].numpy(), q, rtol=2e-3, atol=1e-6)
    # Eq. 9 with p = p_ag(g') (the achieved-goal KDE's density) and eta = 1 / stored transitions
    p = np.exp(log_density(selector.density.model, achieved))
    eta = 1.0 / len(replay)
    dh = p * np.log(p) - (p + eta) * np.log(p + eta)
    expected = (q * dh).sum(-1)
    np.testing.assert_allclose(score.numpy(), expected, rtol=2e-3)
    # the valid candidate of largest score was chosen
    best = score.masked_fill(~ctx.valid, -np.inf).argmax(1)
    for i in range(n):
        if ctx.valid[i].any():
            assert torch.equal(goals[i], ctx.goals[i, best[i]])


def test_before_the_conditional_fit_it_is_mega(pointmaze_replay):
    selector = make(pointmaze_replay, every=50)
    selector.density.fit()  # only the achieved-goal KDE
    assert selector.density.fitted and not selector.conditional_fitted
    obs, env_goal, ag = starts(pointmaze_replay, 3)
    goals = selector.select(obs, env_goal, ag)
    log_p = selector.density.model.log_prob(selector.last.goals)
    assert torch.equal(goals, selector.last.goals[torch.arange(3), log_p.argmin(1)])


def test_conditional_cadence_and_state(pointmaze_replay):
    selector = make(pointmaze_replay, every=3)
    refits = []
    for step in range(1, 8):
        before = selector.joint_density.samples.clone()
        selector.optimization_step(step)
        if not torch.equal(before, selector.joint_density.samples):
            refits.append(step)
    assert refits == [1, 4, 7]  # counted from the first optimisation step
    assert selector.joint_density.samples.shape == (2000, 4)  # (behavioural, achieved) pairs
    fresh = make(pointmaze_replay, every=3)
    fresh.load_state_dict(selector.state_dict())
    x = sample_stored(pointmaze_replay, (5, 10))
    goals = sample_stored(pointmaze_replay, 5)
    torch.manual_seed(0)
    a = selector.scores(goals, x)
    torch.manual_seed(0)
    b = fresh.scores(goals, x)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
