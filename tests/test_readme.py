"""The code blocks marked ``<!-- readme-test: NAME -->`` in README.md and docs/pipeline.md run as written."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "docs" / "pipeline.md"]  # the pages whose examples are marked


def marked_blocks() -> dict[str, tuple[str, str]]:
    """``name -> (page, code)`` of every marked block."""
    pattern = re.compile(r"<!-- readme-test: (\w+) -->\n```python\n(.*?)\n```", re.S)
    blocks: dict[str, tuple[str, str]] = {}
    for page in PAGES:
        for name, code in pattern.findall(page.read_text()):
            assert name not in blocks, f"two blocks are marked {name!r}"
            blocks[name] = (page.relative_to(ROOT).as_posix(), code)
    return blocks


def test_the_readme_marks_its_pipeline_and_the_docs_their_examples():
    blocks = marked_blocks()
    assert blocks["pipeline"][0] == "README.md"
    assert {"compose", "keys"} <= set(blocks)


@pytest.mark.parametrize("name", sorted(marked_blocks()))
def test_readme_block_runs(name):
    page, code = marked_blocks()[name]
    namespace: dict = {"__name__": f"readme_{name}"}
    exec(compile(code, f"{page}:{name}", "exec"), namespace)  # noqa: S102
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
    code = marked_blocks()["pipeline"][1]
    maze = 'env_id = "PointMaze_Medium_Diverse_G-v3"'
    assert maze in code and "total_frames=2_000" in code
    code = code.replace(maze, 'env_id = "FetchReach-v4"').replace("total_frames=2_000", "total_frames=800")
    namespace: dict = {"__name__": "readme_pipeline_fetch"}
    exec(compile(code, "README.md:pipeline (FetchReach-v4)", "exec"), namespace)  # noqa: S102
    import torch

    assert len(namespace["rb"]) == 800 and torch.isfinite(namespace["losses"]["loss_qvalue"])
