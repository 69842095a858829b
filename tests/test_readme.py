"""README.md's code blocks marked ``<!-- readme-test: NAME -->`` run exactly as written."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def marked_blocks() -> dict[str, str]:
    text = README.read_text()
    pattern = re.compile(r"<!-- readme-test: (\w+) -->\n```python\n(.*?)\n```", re.S)
    return {name: code for name, code in pattern.findall(text)}


def test_the_readme_marks_its_pipeline():
    assert "pipeline" in marked_blocks()


@pytest.mark.parametrize("name", sorted(marked_blocks()))
def test_readme_block_runs(name):
    namespace: dict = {"__name__": f"readme_{name}"}
    exec(compile(marked_blocks()[name], f"README.md:{name}", "exec"), namespace)  # noqa: S102
    if name == "pipeline":
        import torch

        rb, selector = namespace["rb"], namespace["selector"]
        assert len(rb) == 2_000 and selector.density.fitted
        assert torch.isfinite(namespace["losses"]["loss_qvalue"])
        # the behavioural goals were chosen by MEGA from past achieved goals, not the env's goals
        data = rb[:]
        assert not bool((data["desired_goal"] == data["env_goal"]).all())


def test_the_pipeline_runs_on_another_goal_env():
    # "swap env_id for any goal env": the network sizes follow the env's specs (FetchReach: 10 + 3 inputs, 4
    # actions, against the maze's 4 + 2 and 2)
    code = marked_blocks()["pipeline"]
    maze = 'env_id = "PointMaze_Medium_Diverse_G-v3"'
    assert maze in code and "total_frames=2_000" in code
    code = code.replace(maze, 'env_id = "FetchReach-v4"').replace("total_frames=2_000", "total_frames=800")
    namespace: dict = {"__name__": "readme_pipeline_fetch"}
    exec(compile(code, "README.md:pipeline (FetchReach-v4)", "exec"), namespace)  # noqa: S102
    import torch

    assert len(namespace["rb"]) == 800 and torch.isfinite(namespace["losses"]["loss_qvalue"])
