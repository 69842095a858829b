"""torchrl-mega: MEGA / OMEGA goal-conditioned exploration as TorchRL components.

Importing the package registers its gymnasium environments (``torchrl_mega/...-v0``).
"""

import sys

if sys.argv[:1] == ["-m"] and "torchrl_mega.campaign" in getattr(sys, "orig_argv", ()):
    # `python -m torchrl_mega.campaign` is importing (seconds): Ctrl-C is one line, not a traceback
    import os
    import signal

    def _stopped_while_starting(signum: int, frame: object) -> None:
        os.write(2, b"stopped (Ctrl-C) while starting: nothing was written\n")
        os._exit(128 + signum)

    signal.signal(signal.SIGINT, _stopped_while_starting)

from torchrl_mega import envs  # noqa: E402, F401  (registers the gymnasium ids)

__version__ = "0.1.0"
