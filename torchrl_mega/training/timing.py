"""Where a training step's time goes: wall time per phase of ``train.py``'s loop (``train.timing=true``)."""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import TypeVar

import torch

T = TypeVar("T")


class PhaseTimer:
    """Accumulates wall time per named phase and reports each phase's share of an interval.

    Phases are timed with :meth:`phase` (a context manager) or :meth:`timed` (around the ``next`` of an
    iterator, e.g. a collector). A phase that runs *inside* another one and is timed by its own code (goal
    selection runs inside the env's reset, in the collector) is declared with ``nested={name: (parent,
    seconds_fn)}``: ``seconds_fn`` returns the cumulative seconds spent in it, which are moved from the
    parent to the nested phase at each :meth:`flush`.

    On CUDA, kernels run asynchronously: with ``synchronize=True`` the device is synchronised at every phase
    boundary so that each phase is charged its own GPU work (slower; only for measuring).

    Args:
        enabled: ``False`` makes every call a no-op (the training default).
        device: the device whose work is synchronised (only if ``synchronize``).
        synchronize: synchronise a CUDA device at phase boundaries. Defaults to ``True`` on CUDA.
        nested: phases measured elsewhere, as ``{name: (parent phase, cumulative seconds function)}``.
        env_steps: the run's env steps when timing starts (a resumed run's counter).

    Example:
        >>> timer = PhaseTimer()
        >>> for x in timer.timed(range(3), "env"):
        ...     with timer.phase("optimise"):
        ...         _ = sum(range(1000))
        >>> shares = timer.flush(env_steps=3)
        >>> sorted(k for k in shares if k.startswith("time_share_"))
        ['time_share_env', 'time_share_optimise', 'time_share_other']
    """

    def __init__(
        self,
        enabled: bool = True,
        device: torch.device | str | None = None,
        synchronize: bool | None = None,
        nested: dict[str, tuple[str, Callable[[], float]]] | None = None,
        env_steps: int = 0,
    ) -> None:
        self.enabled = enabled
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.synchronize = self.device.type == "cuda" if synchronize is None else synchronize
        self.nested = dict(nested or {})
        self._seconds: dict[str, float] = defaultdict(float)
        self._nested_seen = {name: fn() for name, (_, fn) in self.nested.items()}
        self._t0 = time.perf_counter()
        self._steps0 = env_steps

    def _sync(self) -> None:
        if self.synchronize and self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Charges the wall time of the ``with`` block to ``name``."""
        if not self.enabled:
            yield
            return
        self._sync()
        start = time.perf_counter()
        try:
            yield
        finally:
            self._sync()
            self._seconds[name] += time.perf_counter() - start

    def timed(self, iterable: Iterable[T], name: str) -> Iterator[T]:
        """Yields from ``iterable``, charging the time of each ``next`` to ``name``."""
        iterator = iter(iterable)
        while True:
            with self.phase(name):
                try:
                    item = next(iterator)
                except StopIteration:
                    return
            yield item

    def flush(self, env_steps: int) -> dict[str, float]:
        """Shares of the wall time since the last flush per phase (``time_share_<phase>``, ``other`` being
        the untimed rest) and the wall time per env step over that interval (``time_ms_per_env_step``;
        ``env_steps`` is the run's total so far); then starts a new interval. Empty when disabled."""
        if not self.enabled:
            return {}
        now = time.perf_counter()
        seconds = dict(self._seconds)
        for name, (parent, fn) in self.nested.items():
            total = fn()
            inside = total - self._nested_seen[name]
            self._nested_seen[name] = total
            seconds[name] = seconds.get(name, 0.0) + inside
            seconds[parent] = seconds.get(parent, 0.0) - inside
        wall = max(now - self._t0, 1e-12)
        seconds["other"] = max(wall - sum(seconds.values()), 0.0)
        out = {f"time_share_{name}": value / wall for name, value in seconds.items()}
        out["time_ms_per_env_step"] = 1000.0 * wall / max(env_steps - self._steps0, 1)
        self._seconds.clear()
        self._t0, self._steps0 = now, env_steps
        return out
