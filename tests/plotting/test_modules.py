"""The learning-curve code is split into runs / statistics / curves; the old import paths still work."""

import torchrl_mega.plotting as plotting
from torchrl_mega.plotting import curves, runs, statistics


def test_curves_still_exports_every_name_from_its_home_module():
    homes = {**{n: runs for n in runs.__all__}, **{n: statistics for n in statistics.__all__}}
    for name in curves.__all__:
        obj = getattr(curves, name)
        if name in homes:
            assert obj is getattr(homes[name], name), name
    # drawing stays here; loading and statistics moved out
    assert {"plot_curves", "save_figure", "format_steps", "METRIC_LABELS"} <= set(curves.__all__)
    assert {"find_runs", "read_scalars", "load_runs", "group_runs", "write_csv"} <= set(runs.__all__)
    assert {"align", "mean_std", "smooth", "compute_curves", "curves_table"} <= set(statistics.__all__)


def test_package_exports():
    for name in plotting.__all__:
        assert getattr(plotting, name) is not None, name
    assert plotting.compute_curves is statistics.compute_curves and plotting.load_runs is runs.load_runs
