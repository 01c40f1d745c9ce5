"""Starting a process of an SITL instance (`python -m MODULE ARGS`) as a fork of this one, when this one has already
imported MODULE, instead of a new interpreter that imports it all again.

Each process of an instance spends about a CPU-second importing numpy, numba, zenoh and pymavlink before it does
anything (docs/environment.md, "An instance's CPU"); the physics, the flight controller and its MAVLink endpoint
import mostly the same modules. A launcher that imports them once (`preload`) and forks its processes pays that
once. A forked process is what the exec'd one would have been: `sys.argv` and its command line (/proc/PID/cmdline,
ps, pkill -f) read `python -m MODULE ARGS`, its standard input is /dev/null, standard error where asked, the other
inherited descriptors are closed but for `pass_fds`, handlers the parent set for signals are back at their
defaults (ignored signals stay ignored, and the signal mask is inherited, as across exec), its atexit functions are
its own, and it ends with its `main()`'s exit status (1 and a traceback for an exception).

Forking is safe only in a process with one thread (no zenoh session yet, no thread pool: `fcsim sitl` sets
OPENBLAS_NUM_THREADS=1) that preloaded the module; `start` falls back to exec otherwise, so a pytest worker or a
Dask worker that starts an instance gets exec'd processes, as before. Either way no Python code runs between a
fork and an exec (no preexec_fn: unsafe beside other threads); an exec'd process asked to die with its parent
learns its parent's pid from PARENT_PID_ENV and asks Linux itself (`die_with_named_parent`, first in its main()).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import gc
import importlib
import os
import shlex
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from typing import IO

_PRELOADED: set[str] = set()  # modules `start` may fork for (inherited by forked processes)
PARENT_PID_ENV = "FCSIM_PARENT_PID"  # the pid an exec'd process is to die with (die_with_named_parent)
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
try:  # resolved at import, not in a forked child
    _LIBC: ctypes.CDLL | None = ctypes.CDLL(None, use_errno=True)
except OSError:
    _LIBC = None


def die_with_parent(signum: int = signal.SIGTERM) -> None:
    """Ask Linux to send this process `signum` when its parent dies (PR_SET_PDEATHSIG); nothing elsewhere."""
    if _LIBC is not None:
        with contextlib.suppress(AttributeError):
            _LIBC.prctl(PR_SET_PDEATHSIG, signum)


def preload(modules: Iterable[str]) -> None:
    """Import `modules` here, once, so that `start` can fork processes that run them."""
    with contextlib.suppress(ImportError):
        import setproctitle  # noqa: F401  (set up here, where the process's environment is still its own)
    for module in modules:
        importlib.import_module(module)
        _PRELOADED.add(module)


def die_with_named_parent() -> None:
    """First thing in the main() of a process `start` may exec with dies_with_parent: SIGTERM when the parent named
    by PARENT_PID_ENV dies (PR_SET_PDEATHSIG), and exit at once if it died before. The variable is removed, so
    this process's own children are not tied to its parent. Nothing without it (a process started by hand)."""
    named = os.environ.pop(PARENT_PID_ENV, None)
    if named is not None:
        _die_with(int(named) if named.isdigit() else -1)  # not a pid: no parent of this process


def _die_with(parent: int) -> None:
    """SIGTERM when `parent` dies; exit at once if it died before the request took effect."""
    die_with_parent(signal.SIGTERM)
    if os.getppid() != parent:
        os._exit(1)


def single_threaded() -> bool:
    """Whether this process has one thread (Linux: /proc/self/task; elsewhere, never assumed)."""
    try:
        return len(os.listdir("/proc/self/task")) == 1
    except OSError:
        return False


def command_line(pid: int | str) -> list[str]:
    """The words of a process's command line (/proc/PID/cmdline: NUL-separated as exec'd, space-separated where a
    forked process wrote its title, firmware_py.forking). OSError if the process is gone."""
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        return f.read().replace(b"\0", b" ").decode(errors="replace").split()


class ChildProcess:
    """A process started by other means than subprocess.Popen, with the part of Popen's interface the launchers and
    tests use: `poll` and `wait` are the subclass's, signals go by pid while it runs."""

    def __init__(self, pid: int, args: list[str]) -> None:
        self.pid = pid
        self.args = args
        self.returncode: int | None = None  # as Popen: the exit status, or -N when killed by signal N

    def poll(self) -> int | None:
        raise NotImplementedError

    def wait(self, timeout: float | None = None) -> int:
        raise NotImplementedError

    def send_signal(self, signum: int) -> None:
        if self.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signum)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class ForkedProcess(ChildProcess):
    """A child this process forked."""

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere (Popen says 0 then too)
                self.returncode = 0
                return 0
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """The exit status; subprocess.TimeoutExpired after `timeout` s (as Popen)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        delay = 0.0005
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(delay)
            delay = min(2 * delay, 0.02)
        return self.returncode


def start(module: str, args: list[str], *, stdout: IO | int | None = None, stderr: IO | int | None = None,
          pass_fds: tuple[int, ...] = (), dies_with_parent: bool = False, env: dict[str, str] | None = None,
          cwd: str | None = None) -> subprocess.Popen | ForkedProcess:
    """`python -m module *args`, with standard input /dev/null, standard output `stdout` and standard error
    `stderr` (None: this one's; a file, a descriptor or subprocess.DEVNULL), descriptors `pass_fds` kept open, the
    environment `env` (None: this one's) and working directory `cwd` (None: this one's); `dies_with_parent`: it
    gets SIGTERM when this process dies, and exits at once if this one died before it could ask (an exec'd process
    asks in its main(), `die_with_named_parent`). A fork of this process where `module` is preloaded and this
    process has one thread, else a new interpreter."""
    pipes = (subprocess.PIPE, subprocess.STDOUT)
    if module not in _PRELOADED or stdout in pipes or stderr in pipes or not single_threaded():
        # No preexec_fn: Python code between fork and exec is unsafe where other threads run (a gRPC client's
        # in a pytest worker aborted such a child: "epoll_wait error: Bad file descriptor").
        if dies_with_parent:
            env = {**(os.environ if env is None else env), PARENT_PID_ENV: str(os.getpid())}
        return subprocess.Popen([sys.executable, "-m", module, *args], stdin=subprocess.DEVNULL, stdout=stdout,
                                stderr=stderr, pass_fds=pass_fds, env=env, cwd=cwd)
    argv = [sys.executable, "-m", module, *args]
    parent = os.getpid()
    _flush_stdio()  # nothing buffered here is written twice
    # What exists now is never collected in the child: no finaliser of this process's garbage runs there (a file
    # object's would close a descriptor number the child may have reused). Here it is collectable again at once.
    gc.freeze()
    pid = os.fork()
    if pid:
        gc.unfreeze()
        return ForkedProcess(pid, argv)
    code = 1
    try:
        try:
            _become(module, argv, (stdout, stderr), pass_fds, env, cwd)
            if dies_with_parent:
                _die_with(parent)
        except BaseException:  # said, and no main
            traceback.print_exc()
            raise
        code = _run(importlib.import_module(module).main, args)
    finally:
        _flush_stdio()
        os._exit(code)


def _flush_stdio() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()


def _become(module: str, argv: list[str], outputs: tuple[IO | int | None, IO | int | None],
            pass_fds: tuple[int, ...], env: dict[str, str] | None, cwd: str | None) -> None:
    """In the forked child: the state an exec'd `python -m module` would start in; outputs: (stdout, stderr)."""
    _redirect(0, os.devnull, os.O_RDONLY)
    for target, output in enumerate(outputs, start=1):
        if output == subprocess.DEVNULL:
            _redirect(target, os.devnull, os.O_WRONLY)
        elif output is not None:
            fd = output.fileno() if hasattr(output, "fileno") else output
            if fd != target:
                os.dup2(fd, target)
    if cwd is not None:
        os.chdir(cwd)
    keep = sorted({0, 1, 2, *pass_fds})
    for low, high in zip(keep, [*keep[1:], os.sysconf("SC_OPEN_MAX")], strict=True):
        os.closerange(low + 1, high)
    for signum in signal.valid_signals():
        with contextlib.suppress(OSError, ValueError):
            handler = signal.getsignal(signum)
            if callable(handler) and handler is not signal.default_int_handler:
                signal.signal(signum, signal.default_int_handler if signum == signal.SIGINT else signal.SIG_DFL)
    atexit._clear()  # the parent's exit functions are the parent's
    sys.argv = [module, *argv[3:]]
    with contextlib.suppress(ImportError):
        import setproctitle

        setproctitle.setproctitle(shlex.join(argv))
    if env is not None:  # after the title: setproctitle finds its room where the original environment is
        os.environ.clear()
        os.environ.update(env)


def _redirect(fd: int, path: str, flags: int) -> None:
    opened = os.open(path, flags)
    os.dup2(opened, fd)
    os.close(opened)


def _run(main: Callable[[list[str]], int | None], args: list[str]) -> int:
    """main(args)'s exit status, as the interpreter would give it for `sys.exit(main())`; then the atexit functions."""
    try:
        code = main(args)
    except SystemExit as exc:
        code = exc.code
    except KeyboardInterrupt:  # as the interpreter ends then: killed by SIGINT
        atexit._run_exitfuncs()
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        os.kill(os.getpid(), signal.SIGINT)
        code = 128 + signal.SIGINT
    except BaseException:
        traceback.print_exc()
        code = 1
    atexit._run_exitfuncs()
    if code is None:
        return 0
    if isinstance(code, int):
        return code & 0xFF
    print(code, file=sys.stderr)  # sys.exit("message")
    return 1
