"""tests/forked.py runs a script as a new interpreter would: the same exit status, output, argv, cwd, env."""

import os
import signal
import subprocess
import sys
import time

import pytest

from tests.forked import Forked, run_script

SCRIPT = """
import os, sys
if __name__ == "__main__":  # (a forked script is imported once first, for its imports)
    print("out", sys.argv[1:], os.getcwd() == os.environ["WHERE"], os.environ.get("EXTRA"))
    print("err", sys.path[0] == os.path.dirname(os.path.abspath(__file__)), file=sys.stderr)
    if sys.argv[1] == "raise":
        raise ValueError("boom")
    if sys.argv[1] == "wait":
        import time
        time.sleep(60)
    sys.exit(int(sys.argv[1]) if sys.argv[1].isdigit() else sys.argv[1])
"""


@pytest.mark.parametrize("arg", ["0", "3", "raise", "a message"])
def test_a_forked_script_is_what_python_runs(tmp_path, arg):
    script = tmp_path / "script.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "WHERE": str(tmp_path), "EXTRA": "x"}
    real = subprocess.run(
        [sys.executable, str(script), arg], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60
    )
    forked = run_script(script, [arg], cwd=tmp_path, env=env, timeout=60)
    assert forked.returncode == real.returncode
    assert forked.stdout == real.stdout
    if arg == "raise":  # a traceback, whose frames differ (runpy's above the script's)
        assert forked.stderr.splitlines()[-1] == real.stderr.splitlines()[-1] == "ValueError: boom"
    else:
        assert forked.stderr == real.stderr


def test_a_forked_script_takes_signals_and_times_out(tmp_path):
    script = tmp_path / "script.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "WHERE": str(tmp_path)}
    real = subprocess.Popen([sys.executable, str(script), "wait"], cwd=tmp_path, env=env)
    proc = Forked(script, ["wait"], cwd=tmp_path, env=env, start_new_session=True)
    time.sleep(1.0)  # (the real one past its start-up, the forked one in its own session)
    assert proc.poll() is None and os.getpgid(proc.pid) == proc.pid
    for p in (real, proc):
        p.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == real.wait(timeout=30) == -signal.SIGINT  # KeyboardInterrupt, as python
    with pytest.raises(subprocess.TimeoutExpired):
        run_script(script, ["wait"], cwd=tmp_path, env=env, timeout=0.5)
