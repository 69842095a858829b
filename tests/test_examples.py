"""examples/ run as a user runs them."""

import importlib.util
import math
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_td3_omega_on_fetch_push_relabels_with_the_envs_own_rewards():
    result = load("td3_omega_fetch_push").main(frames=2_000)
    assert result["stored"] == 2_000 and result["optim_steps"] == 200
    # every relabeled reward of every sampled batch is the env's compute_reward for the relabeled goal
    assert result["checked_rewards"] == 200 * 256 and result["reward_mismatches"] == 0
    assert math.isfinite(result["loss_qvalue"])
    assert math.isfinite(result["omega_kl"]) and 0 < result["omega_alpha"] <= 1  # OMEGA's alpha was fitted
