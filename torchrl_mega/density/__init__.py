"""Density models over goals as TensorDict modules (appendix C, "Density Modeling").

All share :class:`DensityModel`'s interface: ``fit(samples)`` (a refit, or one online update),
``log_prob(x)``, ``entropy(samples)``, ``fitted``, and ``forward(td)`` writing ``td["log_density"]`` from
``td["achieved_goal"]`` (both keys configurable).

- :class:`KDEDensity`: kernel density estimate, equal to scikit-learn's ``KernelDensity`` (the paper's model).
- :class:`FlowDensity`: RealNVP flow (zuko) trained online with Adam.
- :class:`RNDDensity`: random network distillation, a pseudo log-density (negative prediction error).
"""

from torchrl_mega.density.base import DensityModel, OnlineDensityModel, RunningMeanStd
from torchrl_mega.density.flow import FlowDensity
from torchrl_mega.density.kde import KDEDensity, kde_log_normalizer
from torchrl_mega.density.rnd import RNDDensity

__all__ = [
    "DensityModel",
    "FlowDensity",
    "KDEDensity",
    "OnlineDensityModel",
    "RNDDensity",
    "RunningMeanStd",
    "kde_log_normalizer",
]
