"""torchrl-mega: MEGA / OMEGA goal-conditioned exploration as TorchRL components.

Importing the package registers its gymnasium environments (``torchrl_mega/...-v0``).
"""

import sys
import warnings

if sys.argv[:1] == ["-m"] and "torchrl_mega.campaign" in getattr(sys, "orig_argv", ()):
    # `python -m torchrl_mega.campaign` is importing (seconds): Ctrl-C is one line, not a traceback
    import os
    import signal

    def _stopped_while_starting(signum: int, frame: object) -> None:
        os.write(2, b"stopped (Ctrl-C) while starting: nothing was written\n")
        os._exit(128 + signum)

    signal.signal(signal.SIGINT, _stopped_while_starting)


def _quiet_third_party_notices() -> None:
    """Keeps out of a run's output two notices that the package's own imports set off and that no user of
    the package can act on. Nothing else is filtered."""
    # gymnasium-robotics prints (to stderr, at its first import, which torchrl_mega.envs makes) a notice that
    # its AdroitHand envs' v1 rewards changed; nothing here uses those envs. The notice is an entry of
    # farama_notifications' table, read at that import: drop that entry alone.
    try:
        from farama_notifications import notifications
    except ImportError:  # the table is optional for gymnasium-robotics too
        pass
    else:
        robotics = notifications.get("gymnasium_robotics", {})
        for version in [version for version, text in robotics.items() if "AdroitHand" in text]:
            del robotics[version]
    # torchrl.collectors (imported by torchrl_mega.training) defines four WeightUpdaterBase subclasses of its
    # own, and defining each warns DeprecationWarning (shown under -W default, python -X dev and pytest).
    # Matched by these four class names, so that a user's own subclass still warns.
    warnings.filterwarnings(
        "ignore",
        message=r"Creating (VanillaWeightUpdater|MultiProcessedWeightUpdater|RemoteModuleWeightUpdater|"
        r"RayWeightUpdater) which inherits from WeightUpdaterBase is deprecated",
        category=DeprecationWarning,
    )


_quiet_third_party_notices()

from torchrl_mega import envs  # noqa: E402, F401  (registers the gymnasium ids)

__version__ = "0.1.0"
