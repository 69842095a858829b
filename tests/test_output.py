"""A run prints only the project's own lines: no third-party notices that the project's imports set off."""

import os
import subprocess
import sys

from tests.training.test_train import ROOT, SHORT_EPISODES, run

# what gymnasium-robotics, torchrl's logger and torchrl's collectors module print unless filtered
NOISE = ("AdroitHand", "[torchrl][INFO]", "Initialized LazyTensorStorage", "DeprecationWarning")


def python(code: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "RL_LOGGING_LEVEL"}
    env["PYTHONWARNINGS"] = "default"  # DeprecationWarnings from any module shown, as under python -X dev
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120
    )


def test_train_py_prints_its_progress_bar_and_done_line_only(tmp_path, monkeypatch):
    monkeypatch.delenv("RL_LOGGING_LEVEL", raising=False)
    args = [*SHORT_EPISODES, "env=pointmaze", "selector=mega", "train.total_steps=160", "train.progress=true"]
    proc = run([*args, f"hydra.run.dir={tmp_path}/run"], tmp_path, env={"PYTHONWARNINGS": "default"})
    printed = proc.stdout + proc.stderr
    assert [line for line in NOISE if line in printed] == [], printed[-2000:]
    assert "done: pointmaze / mega / ddpg, 160 env steps" in proc.stdout
    assert "160/160" in proc.stderr  # the progress bar


def test_importing_the_package_prints_nothing():
    proc = python("import torchrl_mega, torchrl_mega.training, torchrl_mega.campaign")
    assert proc.returncode == 0 and proc.stdout + proc.stderr == ""


def test_a_users_own_warnings_and_torchrl_logging_are_left_alone():
    # the filters are narrow: a user's own WeightUpdaterBase subclass still warns, and outside train.py
    # torchrl's INFO lines keep torchrl's default
    proc = python(
        "import torch, torchrl_mega.training\n"
        "from torchrl.collectors import WeightUpdaterBase\n"
        "from torchrl.data import LazyTensorStorage, ReplayBuffer\n"
        "class Mine(WeightUpdaterBase):\n"
        "    pass\n"
        "ReplayBuffer(storage=LazyTensorStorage(10)).extend(torch.zeros(3, 2))\n"
    )
    assert proc.returncode == 0, proc.stderr
    printed = proc.stdout + proc.stderr
    assert "Creating Mine which inherits from WeightUpdaterBase is deprecated" in printed
    assert "Initialized LazyTensorStorage" in printed
    assert "VanillaWeightUpdater" not in printed
