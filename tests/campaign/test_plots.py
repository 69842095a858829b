"""A campaign's figures, drawn from the committed results alone: every title and legend inside the figure."""

from pathlib import Path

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
