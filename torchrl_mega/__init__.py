"""torchrl-mega: MEGA / OMEGA goal-conditioned exploration as TorchRL components.

Importing the package registers its gymnasium environments (``torchrl_mega/...-v0``).
"""

from torchrl_mega import envs  # noqa: F401  (registers the gymnasium ids)

__version__ = "0.1.0"
