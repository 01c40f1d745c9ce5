"""firmware_py.forking: a process forked from a launcher that preloaded its module starts as the exec'd `python -m
MODULE` would have, and ends with its main()'s status; without the preload, or with a second thread, it is exec'd.
Each case runs in a fresh interpreter (a pytest worker has threads: it never forks)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

# The module the launcher starts: reports the state it started in (stdout, one JSON line), then exits as told.
PROBE = '''
import atexit, json, os, signal, sys

def main(argv):
    from firmware_py.forking import PARENT_PID_ENV, command_line, die_with_named_parent

    die_with_named_parent()  # as the instance's processes do first
    fds = []
    for fd in range(256):
        try:
            os.fstat(fd)
            fds.append(fd)
        except OSError:
            pass
    cmdline = command_line("self")
    print(json.dumps({
        "argv": sys.argv, "cmdline": cmdline, "fds": fds, "pid": os.getpid(), "ppid": os.getppid(),
        "stdin_is_devnull": os.path.samestat(os.fstat(0), os.stat(os.devnull)),
        "sigterm_default": signal.getsignal(signal.SIGTERM) is signal.SIG_DFL,
        "sigint_keyboard_interrupt": signal.getsignal(signal.SIGINT) is signal.default_int_handler,
        "sigusr2_ignored": signal.getsignal(signal.SIGUSR2) is signal.SIG_IGN,
        "parent_pid_env": os.environ.get(PARENT_PID_ENV),
    }), flush=True)
    if argv[0] == "sleep":
        signal.pause()
    print("probe's own stderr line", file=sys.stderr)
    atexit.register(lambda: print("probe's atexit", flush=True))
    if argv[0] == "raise":
        raise RuntimeError("the probe failed")
    sys.exit(argv[0] if argv[0] == "a message" else int(argv[0]))


if __name__ == "__main__":
    main(sys.argv[1:])
'''

LAUNCHER = '''
import atexit, json, os, signal, sys, threading
from firmware_py import forking

signal.signal(signal.SIGTERM, lambda *_: None)  # the launcher's own handler: not the child's
signal.signal(signal.SIGUSR2, signal.SIG_IGN)  # ignored: stays ignored, as across exec
atexit.register(lambda: print("launcher's atexit", flush=True))
kept_r, kept_w = os.pipe()
not_passed = os.open(os.devnull, os.O_RDONLY)
mode, code = sys.argv[1], sys.argv[2]
if mode != "not preloaded":
    forking.preload(["probe"])
if mode == "second thread":
    threading.Thread(target=threading.Event().wait, daemon=True).start()
err = open(sys.argv[3], "w")
proc = forking.start("probe", [code, "--flag", "two words"], stderr=err, pass_fds=(kept_w,))
status = proc.wait(timeout=60)
print(json.dumps({"kind": type(proc).__name__, "status": status, "kept": kept_w, "not_passed": not_passed,
                  "launcher": os.getpid()}), flush=True)
'''


def launch(tmp_path: Path, mode: str, code: str) -> tuple[list, dict, str]:
    """(the probe's stdout lines, the launcher's report, the probe's stderr) of one launch."""
    (tmp_path / "probe.py").write_text(PROBE)
    repo = Path(__file__).resolve().parent.parent
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": f"{tmp_path}:{repo}", "OPENBLAS_NUM_THREADS": "1"}
    err = tmp_path / "probe.err"
    out = subprocess.run([sys.executable, "-c", LAUNCHER, mode, code, str(err)], env=env, capture_output=True,
                         text=True, timeout=120, check=True).stdout.splitlines()
    report = json.loads(out[-2])  # then the launcher's own atexit line
    assert out[-1] == "launcher's atexit"
    return out[:-2], report, err.read_text()


def test_a_forked_process_starts_as_an_exec_d_one_and_ends_with_its_status(tmp_path):
    lines, launcher, err = launch(tmp_path, "preloaded", "3")
    assert launcher["kind"] == "ForkedProcess" and launcher["status"] == 3
    probe = json.loads(lines[0])
    assert probe["ppid"] == launcher["launcher"]
    assert probe["argv"] == ["probe", "3", "--flag", "two words"]
    assert probe["cmdline"][1:] == ["-m", "probe", "3", "--flag", "'two", "words'"]  # as ps shows it (shlex.join)
    assert probe["stdin_is_devnull"] and probe["sigterm_default"] and probe["sigint_keyboard_interrupt"]
    assert probe["sigusr2_ignored"]
    assert probe["fds"] == [0, 1, 2, launcher["kept"]]  # the launcher's others (a pipe's other end, a file) closed
    assert err.strip() == "probe's own stderr line"
    assert lines[1:] == ["probe's atexit"]  # its own exit functions ran, the launcher's did not


@pytest.mark.parametrize(("code", "status", "stderr_says"), [("0", 0, ""), ("a message", 1, "a message"),
                                                            ("raise", 1, "RuntimeError: the probe failed")])
def test_a_forked_process_exits_as_the_interpreter_would(tmp_path, code, status, stderr_says):
    _, launcher, err = launch(tmp_path, "preloaded", code)
    assert launcher["status"] == status
    assert stderr_says in err


@pytest.mark.parametrize("mode", ["not preloaded", "second thread"])
def test_without_the_preload_or_with_a_second_thread_the_process_is_exec_d(tmp_path, mode):
    lines, launcher, err = launch(tmp_path, mode, "5")
    assert launcher["kind"] == "Popen" and launcher["status"] == 5
    probe = json.loads(lines[0])
    assert probe["cmdline"][-6:] == ["-m", "probe", "5", "--flag", "two", "words"]  # NUL-separated words
    assert probe["argv"][1:] == ["5", "--flag", "two words"]
    assert launcher["not_passed"] not in probe["fds"] and probe["sigterm_default"]
    assert err.strip() == "probe's own stderr line"


ORPHANING = """
import os, signal, sys, threading
from firmware_py import forking

forking.preload(["probe"])
if sys.argv[1] == "exec":
    threading.Thread(target=threading.Event().wait, daemon=True).start()
proc = forking.start("probe", ["sleep"], dies_with_parent=True)
print(type(proc).__name__, proc.pid, flush=True)
sys.stdin.readline()  # the test has seen the probe start
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.parametrize("how", ["fork", "exec"])
def test_a_process_started_to_die_with_its_parent_does_when_it_is_killed(tmp_path, how):
    """dies_with_parent, forked (PR_SET_PDEATHSIG asked in the child) or exec'd beside a second thread (the child
    asks itself, from PARENT_PID_ENV, which its own children do not inherit): SIGKILL of the parent ends it."""
    (tmp_path / "probe.py").write_text(PROBE)
    repo = Path(__file__).resolve().parent.parent
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": f"{tmp_path}:{repo}", "OPENBLAS_NUM_THREADS": "1"}
    launcher = subprocess.Popen([sys.executable, "-c", ORPHANING, how], env=env, stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, text=True)
    try:
        # The launcher's line and the probe's report (it runs), in either order: both write to the one pipe.
        lines = sorted([launcher.stdout.readline(), launcher.stdout.readline()], key=lambda line: line.startswith("{"))
        kind, pid = lines[0].split()
        probe = json.loads(lines[1])
        assert kind == ("ForkedProcess" if how == "fork" else "Popen") and probe["pid"] == int(pid)
        assert probe["parent_pid_env"] is None  # taken out of its environment (or never set, forked)
        launcher.stdin.write("go\n")
        launcher.stdin.flush()
        assert launcher.wait(timeout=60) == -signal.SIGKILL
        deadline = time.monotonic() + 30
        while _state(pid) not in ("Z", "gone") and time.monotonic() < deadline:
            time.sleep(0.01)
        assert _state(pid) in ("Z", "gone"), "the probe outlived its parent"
    finally:
        launcher.kill()


def _state(pid: str) -> str:
    """A process's state letter (/proc/PID/stat), "gone" once it is."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return "gone"
