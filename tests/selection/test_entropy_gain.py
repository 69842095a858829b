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


def expected_score(selector, achieved, q, eta):
    """Eq. 9 with p = p_ag(g') (the achieved-goal KDE's density), as the reference scales it: the mean over
    the K of q * dH / eta, dH(p) = p log p - (p + eta) log(p + eta)."""
    p = np.exp(log_density(selector.density.model, achieved))
    dh = p * np.log(p) - (p + eta) * np.log(p + eta)
    return (q * dh / eta).mean(-1)


def select_after_episodes(selector, achieved, behavioural):
    """A selection for 2 envs whose pool is the (behavioural, achieved) pairs of the episodes that have
    just ended (``[1, L, G]`` each), handed over as the transform does."""
    start = torch.zeros(2, 2)
    recent_lengths = torch.tensor([achieved.shape[1]])
    return selector.select(
        start, start, start, recent=achieved, recent_lengths=recent_lengths, recent_behavioural=behavioural
    )


def starts(replay, n):
    data = replay[:]
    first = (data["episode_step"].squeeze(-1) == 0).nonzero().squeeze(-1)[:n]
    return data["observation"][first], data["env_goal"][first], data["achieved_goal"][first]


def test_scores_match_an_independent_computation(hindsight_replay, agent):
    replay = hindsight_replay
    selector = make(replay, agent, cutoff=True)
    selector.optimization_step(1)  # the achieved-goal KDE; the conditional ones are off their cadence
    assert not selector.conditional_fitted
    obs, env_goal, ag = starts(replay, 2)
    goals = selector.select(obs, env_goal, ag)
    assert selector.conditional_fitted  # force-fitted before their first use, as the reference
    ctx = selector.last
    achieved, score = ctx.extra["achieved"], ctx.extra["score"]
    n, num, k, g = achieved.shape
    assert (n, num, k, g) == (2, 20, 10, 2)
    # the reference's potential achieved goals: the candidate and the next K - 1 of the flat candidate list
    # of all envs, wrapping around
    flat = ctx.goals.reshape(n * num, g)
    for j in (0, 5, 19, 25, 39):
        expected_window = flat[[(j + i) % (n * num) for i in range(k)]]
        assert torch.equal(achieved.reshape(n * num, k, g)[j], expected_window)
    # q(g'|g) = p(g, g') / p_bg(g), normalised over the K
    pairs = torch.cat([ctx.goals.unsqueeze(2).expand_as(achieved), achieved], -1)
    log_q = (
        log_density(selector.joint_density, pairs)
        - log_density(selector.behavioural_density, ctx.goals)[..., None]
    )
    q = np.exp(log_q - log_q.max(-1, keepdims=True))
    q /= q.sum(-1, keepdims=True)
    np.testing.assert_allclose(ctx.extra["conditional"].numpy(), q, rtol=2e-3, atol=1e-6)
    # Eq. 9 with eta = 1 / stored transitions
    expected = expected_score(selector, achieved, q, 1.0 / len(replay))
    np.testing.assert_allclose(score.numpy(), expected, rtol=2e-3)
    # the reference's argmin: -gain where valid, Q * -1e-8 under the cutoff
    ranked = np.where(ctx.valid.numpy(), -expected, ctx.q.double().numpy() * -1e-8)
    for i in range(n):
        assert torch.equal(goals[i], ctx.goals[i, int(ranked[i].argmin())])


def test_an_invalid_candidate_beats_a_valid_one_of_negative_gain(pointmaze_replay):
    # The reference ranks invalid candidates at Q * -1e-8 (tiny, positive) and valid ones at -gain: a valid
    # candidate in a dense region (negative gain) loses to an invalid one, one of positive gain wins.
    from torchrl_mega.selection.selectors import Candidates

    selector = make(pointmaze_replay, every=50)
    selector.optimization_step(1)
    selector.fit_conditional()
    goals = selector.density.model.samples[:4].reshape(1, 4, 2)  # candidates inside the fitted data
    ctx = Candidates(
        torch.zeros(1, 2),
        torch.zeros(1, 2),
        torch.zeros(1, 2),
        goals,
        q=torch.tensor([[-1.0, -2.0, -20.0, -30.0]]),
        valid=torch.tensor([[True, True, False, False]]),
    )
    score, _ = selector.scores(goals, selector.potential_achieved(goals))
    gains = [-1.0, -0.5]  # both valid candidates of negative gain: an invalid one wins
    selector.scores = lambda g, a: (torch.tensor([gains + [5.0, 6.0]], dtype=torch.float64), score)
    assert int(selector._choose(ctx)) == 2  # argmin of (1, 0.5, 2e-7, 3e-7): the invalid one of highest Q
    gains[1] = 0.1  # a valid candidate of positive gain beats every invalid one
    selector.scores = lambda g, a: (torch.tensor([gains + [5.0, 6.0]], dtype=torch.float64), score)
    assert int(selector._choose(ctx)) == 1


def test_the_conditional_is_force_fitted_before_its_first_use(pointmaze_replay):
    selector = make(pointmaze_replay, every=50)
    selector.density.fit()  # only the achieved-goal KDE
    assert selector.density.fitted and not selector.conditional_fitted
    obs, env_goal, ag = starts(pointmaze_replay, 3)
    selector.select(obs, env_goal, ag)
    assert selector.conditional_fitted and "score" in selector.last.extra  # scored by entropy gain, not MEGA


def test_the_forced_fit_uses_the_pairs_of_episodes_that_just_ended():
    # An empty buffer: the first selection's pool is the ended episodes; their (behavioural, achieved) pairs
    # come with them and fit the conditional, so the first pick is already an entropy-gain pick.
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    selector = make(rb, every=50)
    select_after_episodes(selector, torch.rand(1, 30, 2), torch.full((1, 30, 2), 0.5))
    assert selector.conditional_fitted and "score" in selector.last.extra
    assert torch.allclose(selector.behavioural_density.mean, torch.tensor(0.5))  # on the handed-over pairs


@pytest.mark.parametrize("stored", [0, 6])
def test_eta_counts_the_transitions_of_the_episodes_that_just_ended(stored):
    # The reference stores the ended episodes before it selects: eta = 1 / (stored + handed over), not
    # 1 / stored (which made the first selection's eta 1).
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    torch.manual_seed(0)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    if stored:
        goals = torch.rand(stored, 2)
        rb.extend(TensorDict({"desired_goal": goals, ("next", "achieved_goal"): goals}, [stored]))
    selector = make(rb, every=50)
    select_after_episodes(selector, torch.rand(1, 30, 2), torch.rand(1, 30, 2))
    ctx = selector.last
    expected = expected_score(
        selector, ctx.extra["achieved"], ctx.extra["conditional"].numpy(), 1 / (stored + 30)
    )
    np.testing.assert_allclose(ctx.extra["score"].numpy(), expected, rtol=2e-3)


def test_conditional_cadence_and_state(pointmaze_replay):
    selector = make(pointmaze_replay, every=3)
    refits = []
    for step in range(1, 8):
        before = selector.joint_density.samples.clone()
        selector.optimization_step(step)
        if not torch.equal(before, selector.joint_density.samples):
            refits.append(step)
    assert refits == [3, 6]  # calls k, 2k, ... as the reference's `call % k == 0`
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
