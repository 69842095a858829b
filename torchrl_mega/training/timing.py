"""Where a training step's time goes: wall time per phase of ``train.py``'s loop (``train.timing=true``)."""

from __future__ import annotations

import functools
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import torch

T = TypeVar("T")


class PhaseTimer:
    """Accumulates wall time per named phase and reports each phase's share of an interval.

    Phases are timed with :meth:`phase` (a context manager) or :meth:`timed` (around the ``next`` of an
    iterator, e.g. a collector). A phase that runs *inside* another one is timed from outside the component
    by :meth:`time_calls`, which wraps one method of an object (goal selection, ``selector.select``, runs
    inside the env's reset, in the collector's ``next``), or declared with ``nested={name: (parent,
    seconds_fn)}`` when some other code measures it: ``seconds_fn`` returns the cumulative seconds spent in
    it. Either way, its seconds are moved from the parent to the nested phase at each :meth:`flush`.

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
        self._called: dict[str, float] = defaultdict(float)  # cumulative seconds of the time_calls phases
        # a disabled timer reads nothing, not even the nested phases' counters
        self._nested_seen = {name: fn() for name, (_, fn) in self.nested.items()} if enabled else {}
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

    def time_calls(self, owner: object, method: str, name: str, *, inside: str) -> Callable[[], None]:
        """Charges every call of ``owner.<method>`` to phase ``name``, moving its time out of ``inside``.

        The method is replaced on the instance by a timed wrapper (an instance attribute shadows the class's
        method, so the component itself measures nothing); a disabled timer wraps nothing. The wrapper is not
        picklable: save the owner's ``state_dict``, as checkpoints do, or remove the wrapper first.

        Args:
            owner: the object whose method is timed, e.g. the goal selector.
            method: the method's name, e.g. ``"select"``.
            name: the phase its calls are reported as (``time_share_<name>``).
            inside: the phase its calls run within (the collector's ``"env"`` for goal selection).

        Returns:
            A function that removes the wrapper.

        Example:
            >>> class Selector:
            ...     def select(self):
            ...         return sum(range(10_000))
            >>> selector, timer = Selector(), PhaseTimer()
            >>> remove = timer.time_calls(selector, "select", "selection", inside="env")
            >>> with timer.phase("env"):
            ...     _ = selector.select()
            >>> shares = timer.flush(env_steps=1)
            >>> shares["time_share_selection"] > 0, shares["time_share_env"] < 1
            (True, True)
            >>> remove()
            >>> "select" in vars(selector)
            False
        """
        if not self.enabled:
            return lambda: None
        had_own = method in vars(owner)
        original = getattr(owner, method)

        @functools.wraps(original)
        def timed(*args: Any, **kwargs: Any) -> Any:
            self._sync()  # on CUDA, charge the caller's queued work to the caller
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self._sync()
                self._called[name] += time.perf_counter() - start

        setattr(owner, method, timed)
        self.nested[name] = (inside, lambda: self._called[name])
        self._nested_seen.setdefault(name, self._called[name])

        def remove() -> None:
            if had_own:
                setattr(owner, method, original)
            else:
                delattr(owner, method)

        return remove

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
