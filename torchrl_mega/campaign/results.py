"""The results copy: each run's small artefacts, mirrored from its run directory into the repository
(``results/<campaign>/<run>/``) so that figures can be redrawn from a clone alone. Checkpoints stay out.

A copy holds ``.hydra/config.yaml`` and ``.hydra/overrides.yaml`` (what the run was started with, the
layout :func:`torchrl_mega.plotting.load_run` reads), ``config.yaml`` (that config with its interpolations
resolved), ``logs/scalars/*.csv`` and, once the run has finished, ``summary.json``. Every file is replaced
atomically, and files the run no longer has (e.g. of a lost run restarted from scratch) are removed. A scalar
CSV of the run that does not read (a damaged row, which a resume keeps and names) never replaces a copy that
does: the copy is kept, with a warning naming both files.
"""

from __future__ import annotations

import os
import threading
import warnings
from collections.abc import Callable
from pathlib import Path

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from torchrl_mega.plotting.runs import PlotInputError, read_scalars
from torchrl_mega.training.progress import SUMMARY_FILE

__all__ = ["ResultsSync", "copy_results"]

_HYDRA_FILES = (Path(".hydra") / "config.yaml", Path(".hydra") / "overrides.yaml")
_RESOLVED = Path("config.yaml")


def _sources(run_dir: Path) -> list[Path]:
    """The artefacts of ``run_dir`` to copy, relative to it."""
    files = [p for p in _HYDRA_FILES if (run_dir / p).is_file()]
    files += sorted(p.relative_to(run_dir) for p in (run_dir / "logs" / "scalars").glob("*.csv"))
    if (run_dir / SUMMARY_FILE).is_file():
        files.append(Path(SUMMARY_FILE))
    return files


def _signature(run_dir: Path, files: list[Path]) -> tuple:
    out = []
    for rel in files:
        try:
            st = (run_dir / rel).stat()
        except OSError:
            continue
        out.append((str(rel), st.st_size, st.st_mtime_ns))
    return tuple(out)


def _replace(dst: Path, data: bytes) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, dst)
    except OSError:
        tmp.unlink(missing_ok=True)  # (a full disk: no half-written copy is left behind)
        raise


def _keeps_good_copy(source: Path, copy: Path) -> bool:
    """Whether ``copy`` (a scalar CSV that reads) must stay over ``source`` (the run's, which does not)."""
    if copy.parent.name != "scalars" or copy.suffix != ".csv" or not copy.is_file():
        return False
    try:
        read_scalars(source)
        return False
    except PlotInputError as damaged:
        try:
            read_scalars(copy)
        except PlotInputError:
            return False  # both damaged: the run's is the newer
        warnings.warn(f"{damaged}; its results copy {copy} reads and is kept", stacklevel=3)
        return True


def copy_results(run_dir: str | Path, dest: str | Path) -> list[Path]:
    """Mirrors the small artefacts of ``run_dir`` into ``dest`` (see the module docstring) and returns
    the files copied. A run directory that does not exist copies nothing and removes nothing.

    Example:
        >>> import tempfile
        >>> run, dest = Path(tempfile.mkdtemp()), Path(tempfile.mkdtemp()) / "mega_s0"
        >>> (run / "logs" / "scalars").mkdir(parents=True)
        >>> _ = (run / "logs" / "scalars" / "test_success.csv").write_text("100,0.5\\n")
        >>> [str(p) for p in copy_results(run, dest)]
        ['logs/scalars/test_success.csv']
    """
    run_dir, dest = Path(run_dir), Path(dest)
    if not run_dir.is_dir():
        return []
    files = _sources(run_dir)
    copied = []
    for rel in files:
        try:
            data = (run_dir / rel).read_bytes()
        except OSError:  # e.g. a CSV the run is rewriting at this moment: the next copy takes it
            continue
        if _keeps_good_copy(run_dir / rel, dest / rel):
            continue
        _replace(dest / rel, data)
        copied.append(rel)
    config = run_dir / _HYDRA_FILES[0]
    if config.is_file():
        try:
            resolved = OmegaConf.to_yaml(OmegaConf.load(config), resolve=True)
        except OmegaConfBaseException:
            resolved = None
        if resolved is not None:
            _replace(dest / _RESOLVED, resolved.encode())
    keep = {dest / rel for rel in files} | {dest / _RESOLVED}
    for path in dest.rglob("*") if dest.is_dir() else []:
        if path.is_file() and path not in keep:
            path.unlink()
    return copied


class ResultsSync:
    """Copies every run's artefacts whose files changed, every ``every`` seconds in a background thread
    (so a checkpoint's logs reach the repository within ``every`` seconds), and once more on exit.

    A copy the disk refuses (full, read-only) is retried at every pass; ``problem`` says what failed until
    a pass copies everything, and ``on_problem`` hears of each new problem once.

    Args:
        run_dirs: ``{run name: its run directory}``.
        results_dir: the campaign's results folder (``<results_dir>/<run name>/``).
        every: seconds between passes.
        on_problem: called with a one-line description of a copy that failed.
    """

    def __init__(
        self,
        run_dirs: dict[str, Path],
        results_dir: Path,
        every: float = 60.0,
        on_problem: Callable[[str], None] | None = None,
    ) -> None:
        self.run_dirs, self.results_dir, self.every = run_dirs, Path(results_dir), float(every)
        self.on_problem = on_problem
        self.problem: str | None = None
        self._seen: dict[str, tuple] = {}
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def sync(self) -> list[str]:
        """One pass; returns the runs copied."""
        copied, problems = [], []
        with self._lock:
            for name, run_dir in self.run_dirs.items():
                if not run_dir.is_dir():
                    continue
                signature = _signature(run_dir, _sources(run_dir))
                if signature and signature != self._seen.get(name):
                    try:
                        copy_results(run_dir, self.results_dir / name)
                    except OSError as err:
                        where = err.filename or self.results_dir / name
                        problems.append(f"cannot write {where} ({err.strerror or err})")
                        continue
                    self._seen[name] = signature
                    copied.append(name)
            problem = None
            if problems:
                problem = problems[0] + (f" and {len(problems) - 1} more" if len(problems) > 1 else "")
                if problem != self.problem and self.on_problem is not None:
                    self.on_problem(f"results copy: {problem}; retried at the next pass")
            self.problem = problem
        return copied

    def _loop(self) -> None:
        while not self._stop.wait(self.every):
            self.sync()

    def __enter__(self) -> ResultsSync:
        self.sync()
        self._thread = threading.Thread(target=self._loop, name="results-sync", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.sync()
