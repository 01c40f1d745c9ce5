"""A fork server for SITL instances: one process that has imported and warmed up all that an instance runs, and
forks `python -m MODULE ARGS` for its client on request, so that a test suite starting dozens of instances pays the
imports and warm-ups once instead of once per instance.

`fcsim sitl` started as a new interpreter spends about 1.7 CPU-s importing numpy, numba, zenoh and pymavlink,
loading numba's registries and designing the controllers before its first tick (docs/environment.md, "An
instance's CPU"); forked from here it starts with all of that done. fcsim.testing.start_sitl uses one server per
test process (docs/testing.md); anything else may too:

    with ForkServer() as server:
        proc = server.start("fcsim.cli", ["sitl", "--instance", "3"], stdout=log, stderr=log)
        ...
        proc.terminate(); proc.wait()

A served process is what `python -m MODULE ARGS` exec'd by its client would be (firmware_py.forking.start forks
it: its command line, standard input /dev/null, the client's standard output and error descriptors, environment
and working directory), except that its parent is the server: the client sees it through a `ServedProcess`, which
has the part of subprocess.Popen's interface the tests use, its exit status reported by the server. The server dies
with its client (PR_SET_PDEATHSIG) and every served process with the server, so nothing outlives a killed test run.

The protocol, on a Unix SOCK_SEQPACKET pair (one JSON message a packet): the client sends {"module", "args",
"env", "cwd", "outputs"} with the standard output and error descriptors attached (SCM_RIGHTS; "outputs" says
which of the two were sent); the server answers {"pid": N} or {"error": TEXT}, and later {"exited": N, "code": C}
(C as Popen's returncode: -S when killed by signal S). It sends {"ready": true} once its warm-up is done.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import IO, Any

from firmware_py import forking
from firmware_py.forking import PARENT_PID_ENV, ChildProcess, die_with_named_parent

MAX_MESSAGE = 1 << 20  # bytes: a request carries an environment
SERVER_MODULE = "fcsim.sitl.forkserver"
SERVED_MODULES = ("fcsim.cli", "fcsim.commands.sitl")  # forked from here; the instance's processes too (launcher)


# --- the server -------------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    """`python -m fcsim.sitl.forkserver FD`: serve the client at the other end of socket FD until it closes it."""
    die_with_named_parent()
    args = sys.argv[1:] if argv is None else argv
    sock = socket.socket(fileno=int(args[0]))
    # A Ctrl-C at the client's terminal is for the served processes (forked, they get Python's own handler back);
    # the server ends when its client closes the socket or dies.
    signal.signal(signal.SIGINT, _ignore)
    _warm_up()
    _send(sock, {"ready": True})
    return serve(sock)


def _ignore(_signum: int, _frame: object) -> None:
    pass


def _warm_up() -> None:
    """What `fcsim sitl` would import and warm up, done once here for the default instance (mueller2014, LQI);
    a served launcher warms up another vehicle or controller itself, as ever."""
    forking.preload(SERVED_MODULES)  # fcsim.cli first: its environment defaults before numpy (OPENBLAS_NUM_THREADS)
    from fcsim.sitl.launcher import InstanceConfig, warm_up_processes

    warm_up_processes(InstanceConfig(0))  # and the process modules


def serve(sock: socket.socket) -> int:
    """Answer requests and report exits until the client closes `sock`. One thread throughout, so that a fork is
    safe: a served process's exit is seen on its pidfd."""
    poller = select.poll()
    poller.register(sock, select.POLLIN)
    running: dict[int, forking.ForkedProcess | subprocess.Popen] = {}  # pidfd -> its process
    while True:
        for fd, _events in poller.poll():
            if fd != sock.fileno():
                proc = running.pop(fd)
                poller.unregister(fd)
                os.close(fd)
                _send(sock, {"exited": proc.pid, "code": proc.wait()})
                continue
            try:
                data, fds, _flags, _addr = socket.recv_fds(sock, MAX_MESSAGE, 2)
            except ConnectionError:
                data, fds = b"", []
            if not data:
                return 0  # the client is done (its served processes stay until they end)
            try:
                proc = _start(json.loads(data), fds)
            except Exception as exc:  # told to the client, which raises it
                _send(sock, {"error": f"{type(exc).__name__}: {exc}"})
                continue
            finally:
                for received in fds:
                    os.close(received)
            pidfd = os.pidfd_open(proc.pid)
            running[pidfd] = proc
            poller.register(pidfd, select.POLLIN)
            _send(sock, {"pid": proc.pid})


def _start(request: dict[str, Any], fds: list[int]):
    """Fork the requested process (firmware_py.forking.start), dying with this server."""
    received = iter(fds)
    outputs = [next(received) if sent else None for sent in request["outputs"]]
    env = {k: v for k, v in request["env"].items() if k != PARENT_PID_ENV}  # it dies with this server, not the client
    return forking.start(request["module"], list(request["args"]), stdout=outputs[0], stderr=outputs[1], env=env,
                         cwd=request["cwd"], dies_with_parent=True)


def _send(sock: socket.socket, message: dict[str, Any]) -> None:
    sock.send(json.dumps(message).encode())


# --- the client -------------------------------------------------------------------------------------------------
def _descriptor(output: IO | int | None, opened: contextlib.ExitStack) -> int | None:
    """The descriptor to send for a standard output or error: a file's, a number, /dev/null's for DEVNULL."""
    if output is None:
        return None
    if output == subprocess.DEVNULL:
        return opened.enter_context(open(os.devnull, "wb")).fileno()
    return output.fileno() if hasattr(output, "fileno") else int(output)


class ServedProcess(ChildProcess):
    """A process forked by a ForkServer (Popen-like); its exit status comes from the server."""

    def __init__(self, pid: int, args: list[str], server: ForkServer) -> None:
        super().__init__(pid, args)
        self._server = server

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """The exit status; subprocess.TimeoutExpired after `timeout` s (as Popen)."""
        with self._server.changed:
            if not self._server.changed.wait_for(lambda: self.returncode is not None, timeout):
                raise subprocess.TimeoutExpired(self.args, timeout)
        assert self.returncode is not None
        return self.returncode


class ServerError(RuntimeError):
    """The fork server is gone or refused a request."""


class ForkServer:
    """A fork server (this module's `main`) started for this process, and the processes it forked for it.

    env: the environment the server starts with (default this process's); the modules it imported were imported
    under it, so a process that needs another (`matches`) is better exec'd by its caller."""

    def __init__(self, env: dict[str, str] | None = None, ready_timeout: float = 300.0) -> None:
        self.env = dict(os.environ if env is None else env)
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._sock = ours
        self.process = subprocess.Popen(
            [sys.executable, "-m", SERVER_MODULE, str(theirs.fileno())], pass_fds=(theirs.fileno(),),
            stdin=subprocess.DEVNULL, env={**self.env, PARENT_PID_ENV: str(os.getpid())})
        theirs.close()
        self.changed = threading.Condition()  # notified on every message
        self._replies: list[dict[str, Any]] = []
        self._served: dict[int, ServedProcess] = {}
        self._requesting = threading.Lock()  # one request at a time: replies come in order
        self.ready = False
        self.alive = True
        self._reader = threading.Thread(target=self._read, name="fork server reader", daemon=True)
        self._reader.start()
        with self.changed:
            if not self.changed.wait_for(lambda: self.ready or not self.alive, ready_timeout):
                self.close()
                raise ServerError(f"the fork server did not come up within {ready_timeout:g} s")
        if not self.ready:
            raise ServerError(f"the fork server exited with {self.process.wait()} before it was ready")

    def matches(self, env: dict[str, str], ignore: frozenset[str] = frozenset({"PYTEST_CURRENT_TEST"})) -> bool:
        """Whether a process with environment `env` may be forked here: the server's environment but for `ignore`
        (variables that no import reads) and PARENT_PID_ENV."""
        def strip(e: dict[str, str]) -> dict[str, str]:
            return {k: v for k, v in e.items() if k not in ignore and k != PARENT_PID_ENV}

        return self.alive and strip(env) == strip(self.env)

    def start(self, module: str, args: list[str], *, stdout: IO | int | None = None, stderr: IO | int | None = None,
              env: dict[str, str] | None = None, cwd: str | None = None, dies_with_parent: bool = True,
              timeout: float = 30.0) -> ServedProcess:
        """`python -m module *args` forked by the server (firmware_py.forking.start's signature): standard input
        /dev/null, standard output and error `stdout`, `stderr` (a file, a descriptor or subprocess.DEVNULL; None:
        the server's, which are this process's at its start), environment `env` (default this process's), working
        directory `cwd` (default this process's). It always dies with the server, which dies with this process
        (dies_with_parent False is refused)."""
        if not dies_with_parent:
            raise ValueError("a served process always dies with its fork server")
        with contextlib.ExitStack() as opened:
            outputs = [_descriptor(o, opened) for o in (stdout, stderr)]
            request = {"module": module, "args": list(args), "env": dict(os.environ if env is None else env),
                       "cwd": os.getcwd() if cwd is None else str(cwd), "outputs": [o is not None for o in outputs]}
            return self._request(module, args, request, [o for o in outputs if o is not None], timeout)

    def _request(self, module: str, args: list[str], request: dict[str, Any], fds: list[int],
                 timeout: float) -> ServedProcess:
        with self._requesting:
            if not self.alive:
                raise ServerError("the fork server has exited")
            try:
                socket.send_fds(self._sock, [json.dumps(request).encode()], fds)
            except OSError as exc:
                raise ServerError(f"the fork server is gone: {exc}") from None
            with self.changed:
                if not self.changed.wait_for(lambda: self._replies or not self.alive, timeout):
                    raise ServerError(f"the fork server did not answer within {timeout:g} s")
                if not self._replies:
                    raise ServerError("the fork server exited")
                reply = self._replies.pop(0)
        if "error" in reply:
            raise ServerError(f"the fork server could not start {module}: {reply['error']}")
        proc = reply["process"]
        proc.args = [sys.executable, "-m", module, *args]
        return proc

    def _read(self) -> None:
        """The reader thread: replies to requests in order, exits as they come; at the end, the served processes
        still running are reported killed (they die with the server)."""
        while True:
            try:
                data = self._sock.recv(MAX_MESSAGE)
            except OSError:
                data = b""
            if not data:
                self._orphaned()
                return
            with self.changed:
                message = json.loads(data)
                if "exited" in message:
                    self._served.pop(message["exited"]).returncode = message["code"]
                elif "ready" in message:
                    self.ready = True
                else:
                    if "pid" in message:  # registered before its exit can be read
                        message["process"] = self._served[message["pid"]] = ServedProcess(message["pid"], [], self)
                    self._replies.append(message)
                self.changed.notify_all()

    def _orphaned(self, grace_s: float = 2.0) -> None:
        """The server is gone: SIGTERM reached the processes it served (PR_SET_PDEATHSIG); each is reported killed
        by it once it is gone (or after grace_s)."""
        with self.changed:
            self.alive = False
            self.changed.notify_all()
            orphans = list(self._served.values())
        deadline = time.monotonic() + grace_s
        while time.monotonic() < deadline and any(os.path.exists(f"/proc/{p.pid}") for p in orphans):
            time.sleep(0.01)
        with self.changed:
            for proc in orphans:
                proc.returncode = -signal.SIGTERM
            self._served.clear()
            self.changed.notify_all()

    def close(self, timeout: float = 10.0) -> None:
        """End the server: the processes it forked stop with it (SIGTERM)."""
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()
        try:
            self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._reader.join(timeout)

    def __enter__(self) -> ForkServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


if __name__ == "__main__":
    sys.exit(main())
