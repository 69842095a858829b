"""The documentation site builds with no warning: a broken link or a docstring that does not parse fails."""

import importlib
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODULES = (
    "agent",
    "replay",
    "selection",
    "density",
    "envs",
    "training",
    "campaign",
    "plotting",
    "keys",
    "stats",
)
MODULES += ("config",)
# documented under another name: the function the submodule of the same name shadows, and a re-export
ELSEWHERE = {"torchrl_mega.selection.entropy_gain": "torchrl_mega.selection.entropy.entropy_gain"}
ELSEWHERE["torchrl_mega.density.RunningMeanStd"] = "torchrl_mega.stats.RunningMeanStd"
MISSING = [name for name in ("sphinx", "myst_parser", "furo") if importlib.util.find_spec(name) is None]


def test_the_site_builds_without_warnings(tmp_path):
    if MISSING:
        reason = f"the docs build needs {', '.join(MISSING)}: pip install -e '.[docs]'"
        print(reason)
        pytest.skip(reason)
    # -W: every warning is an error; --keep-going lists them all; -E: nothing cached; into tmp_path only
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-E", "-q", "-b", "html"]
    command += ["-d", str(tmp_path / "doctrees"), str(ROOT / "docs"), str(tmp_path / "html")]
    proc = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0 and "WARNING" not in proc.stderr, proc.stderr[-5000:]
    html = tmp_path / "html"
    # every page, the results and the API of every module are there
    for page in (
        "index",
        "getting-started",
        "pipeline",
        "training",
        "stopping",
        "sweeps",
        "paper",
        "RESULTS",
    ):
        assert (html / f"{page}.html").exists(), page
    assert "Example" in (html / "api" / "selection.html").read_text()
    # the API reference lists every public name of every module (its __all__, else what it defines)
    documented = set()
    for page in (html / "api").glob("*.html"):
        documented |= set(re.findall(r'id="(torchrl_mega\.[\w.]+)"', page.read_text()))
    undocumented = []
    for short in MODULES:
        module = importlib.import_module(f"torchrl_mega.{short}")
        names = getattr(module, "__all__", None) or [
            name
            for name, value in vars(module).items()
            if not name.startswith("_") and getattr(value, "__module__", None) == module.__name__
        ]
        full = [ELSEWHERE.get(f"{module.__name__}.{name}", f"{module.__name__}.{name}") for name in names]
        undocumented += [name for name in full if name not in documented]
    assert undocumented == []
