"""A campaign's figures, drawn from the committed results alone: every title and legend inside the figure."""

import shutil
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from torchrl_mega.campaign import draw_figure, load_campaign

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["central_pointmaze", "figure3_pointmaze"])
def test_titles_and_legends_fit_inside_the_figure(name):
    campaign = load_campaign("pointmaze")
    figure = next(f for f in campaign.figures if f.name == name)
    fig = draw_figure(campaign, figure, ROOT / "results" / "pointmaze")
    assert fig is not None  # (results/pointmaze holds MEGA seed 0's run)
    canvas = FigureCanvasAgg(fig)  # (as save_figure draws it)
    canvas.draw()
    renderer = canvas.get_renderer()
    width, height = fig.bbox.width, fig.bbox.height
    for artist in (fig._suptitle, *fig.legends):
        box = artist.get_window_extent(renderer)
        assert box.x0 >= 0 and box.x1 <= width and box.y0 >= 0 and box.y1 <= height, (name, artist, box)


def test_a_method_is_drawn_from_its_finished_seeds_and_names_the_unfinished(tmp_path):
    """MEGA seed 0 ended; seeds 1 and 2 stopped early: the curve is seed 0's alone (a mean over 3 seeds to
    20k, then 1 would change meaning along it), solid; the legend names the unfinished seeds."""
    campaign = load_campaign("pointmaze")
    figure = next(f for f in campaign.figures if f.name == "central_pointmaze")
    results = tmp_path / "results"
    shutil.copytree(ROOT / "results" / "pointmaze" / "mega_s0", results / "mega_s0")
    for seed, stop in ((1, 20_000), (2, 50_000)):  # (unfinished: no summary.json, logs to `stop`)
        run = shutil.copytree(
            results / "mega_s0", results / f"mega_s{seed}", ignore=shutil.ignore_patterns("summary.json")
        )
        for csv in (run / "logs" / "scalars").glob("*.csv"):
            rows = [r for r in csv.read_text().splitlines() if int(float(r.split(",")[0])) <= stop]
            csv.write_text("".join(f"{r.split(',')[0]},0.5\n" for r in rows))
    fig = draw_figure(campaign, figure, results)
    (line,) = [ln for ln in fig.axes[0].get_lines() if ln.get_color() == "C0"]
    solved = np.loadtxt(results / "mega_s0" / "logs" / "scalars" / "test_success.csv", delimiter=",")
    assert line.get_linestyle() == "-"
    np.testing.assert_allclose(line.get_ydata(), solved[:, 1])  # seed 0's curve: no 0.5 of the others
    (legend,) = fig.legends
    texts = [" ".join(t.get_text().split()) for t in legend.get_texts()]  # (labels wrap to the panel)
    assert "MEGA (1 seed; not drawn, unfinished: mega_s1 at 20k, mega_s2 at 50k)" in texts
    shutil.rmtree(results / "mega_s0")  # no finished seed: the unfinished ones, dashed
    fig = draw_figure(campaign, figure, results)
    (line,) = [ln for ln in fig.axes[0].get_lines() if ln.get_color() == "C0"]
    assert line.get_linestyle() == "--"
    texts = [" ".join(t.get_text().split()) for t in fig.legends[0].get_texts()]
    assert "MEGA (2 seeds; unfinished: mega_s1 at 20k, mega_s2 at 50k)" in texts
