"""A script (or ``-m`` module) run as its command line runs it, in a fork of the test process instead of a
new interpreter.

``python train.py ...`` spends most of its start-up importing torch, torchrl and gymnasium (6.5 s of CPU on
the 2-core machine for a bad override's one-line error, more than a tiny run's training). A forked child of
a process that has imported them starts at once and is otherwise the command: its own process (pid, signal
handlers, exit status, cwd, environment), ``sys.argv``, ``__name__ == "__main__"``, its output on file
descriptors 1 and 2, and an uncaught exception printed as a traceback with exit status 1. What it does not
see is what happens at a fresh interpreter's start (import-time warnings and prints, ``PYTHONWARNINGS``
other than ``ignore`` or unset): a test of those runs a real subprocess. The script is imported once in
the test process first (its imports, for every later child): its work must be under
``if __name__ == "__main__":``, as train.py's, the benchmarks' and the packages' ``__main__`` modules' is.
"""

from __future__ import annotations

import importlib.util
import os
import runpy
import signal
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

_IMPORTED: set[Path | str] = set()


def _import_once(script: Path | None, module: str | None) -> None:
    # the command's imports, once per test process: what each child would otherwise import anew
    key = script or module
    if key in _IMPORTED:
        return
    if script is not None:
        spec = importlib.util.spec_from_file_location(f"_forked_{script.stem}", script)
        spec.loader.exec_module(importlib.util.module_from_spec(spec))  # (not "__main__": nothing runs)
    else:
        importlib.import_module(f"{module}.__main__")  # (its `if __name__ == "__main__"` part does not run)
    _IMPORTED.add(key)


def _child(
    script: Path | None, module: str | None, args: Sequence[str], cwd: Path, env: Mapping[str, str], out: int,
    err: int, new_session: bool,
) -> int:  # fmt: skip
    if new_session:
        os.setsid()
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(env)
    os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
    os.dup2(out, 1)
    os.dup2(err, 2)
    sys.stdin = open(0, closefd=False)  # noqa: SIM115 - the process's own streams, as a new interpreter's
    sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
    sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    warnings.resetwarnings()  # pytest's filters are not the command's
    if env.get("PYTHONWARNINGS") == "ignore":
        warnings.simplefilter("ignore")
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()  # a test's compose() in this process must not leak into the run
    sys.argv = [str(script) if script is not None else module, *args]
    sys.path.insert(0, str(script.parent) if script is not None else os.getcwd())  # as `python` puts it
    try:
        if script is not None:
            runpy.run_path(str(script), run_name="__main__")
        else:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
        return 0
    except SystemExit as stop:
        if stop.code is None or isinstance(stop.code, int):
            return stop.code or 0
        print(stop.code, file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # as python ends on one: the traceback, then killed by SIGINT
        traceback.print_exc()
        sys.stdout.flush()
        sys.stderr.flush()
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGINT)
        return 1
    except BaseException:
        traceback.print_exc()
        return 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()


class Forked:
    """A started command, as much of ``subprocess.Popen`` as the tests use: ``pid``, ``poll``, ``wait``,
    ``returncode``, ``send_signal``; its output goes to temporary files (``capture=True``, read by
    :meth:`output`) or nowhere."""

    def __init__(
        self,
        target: str | Path,
        args: Sequence[str],
        *,
        cwd: str | Path,
        env: Mapping[str, str],
        capture: bool = False,
        start_new_session: bool = False,
    ) -> None:
        """``target``: a script's path, or ``"-m module"``."""
        script, module = (
            (None, str(target)[3:]) if str(target).startswith("-m ") else (Path(target).resolve(), None)
        )
        _import_once(script, module)
        self.args = [str(target), *args]
        self.returncode: int | None = None
        self.stdout = tempfile.TemporaryFile() if capture else open(os.devnull, "wb")  # noqa: SIM115
        self.stderr = tempfile.TemporaryFile() if capture else open(os.devnull, "wb")  # noqa: SIM115
        sys.stdout.flush()
        sys.stderr.flush()
        self.pid = os.fork()
        if self.pid == 0:  # the child: never returns into pytest
            code = 1
            try:
                code = _child(
                    script, module, args, Path(cwd), env, self.stdout.fileno(), self.stderr.fileno(),
                    start_new_session,
                )  # fmt: skip
            finally:
                os._exit(code)
        if not capture:  # (the child has its own copies)
            self.stdout.close()
            self.stderr.close()

    def poll(self) -> int | None:
        if self.returncode is None:
            done, status = os.waitpid(self.pid, os.WNOHANG)
            if done:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(0.05)
        return self.returncode

    def send_signal(self, signum: int) -> None:
        if self.returncode is None:
            os.kill(self.pid, signum)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def output(self) -> tuple[str, str]:
        """What it wrote to stdout and stderr (``capture=True``); closes the files."""
        texts = []
        for f in (self.stdout, self.stderr):
            f.seek(0)
            texts.append(f.read().decode(errors="replace"))
            f.close()
        return texts[0], texts[1]


def run_script(
    target: str | Path,
    args: Sequence[str],
    *,
    cwd: str | Path,
    env: Mapping[str, str],
    timeout: float,
) -> subprocess.CompletedProcess:
    """``subprocess.run([sys.executable, target, *args], cwd=cwd, env=env, capture_output=True, text=True,
    timeout=timeout)``, forked (see the module docstring); ``target`` a script or ``"-m module"``."""
    proc = Forked(target, args, cwd=cwd, env=env, capture=True)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        proc.output()
        raise
    stdout, stderr = proc.output()
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
