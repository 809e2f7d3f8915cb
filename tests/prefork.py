"""Start ``python -m sim`` and ``python -m offboard.cli`` for the tests from one pre-imported process per worker.

The suite starts about 150 emulators and apps. Each paid 0.3 CPU-s of interpreter start and imports (numpy,
asyncio, pymavlink's dialects, the emulator's own modules) before its first step: about 45 CPU-s of a suite that
is CPU-bound on two cores (docs/lockstep.md). A *fork server* imports those modules once, then forks one child
per start. The child is the real program: it sets ``sys.argv``, the working directory and the environment it was
asked for, puts the caller's pipes on its stdin, stdout and stderr, and runs the module as ``__main__`` exactly as
``python -m`` does (:func:`runpy.run_module`). Only the imports are shared, as copy-on-write memory.

* :func:`spawn_module` is the asyncio side: it returns a :class:`ForkedProcess` with the part of
  :class:`asyncio.subprocess.Process` the tests use (``pid``, ``returncode``, ``stdout``, ``stderr``, ``wait``,
  ``communicate``, ``terminate``, ``kill``, ``send_signal``). Without a server (``IDAPBC_TEST_PREFORK=0``, or a
  module the server does not serve) it starts an ordinary subprocess.
* The server (``python -m tests.prefork SOCKET``) listens on a Unix socket. One connection per child: the request
  (JSON and three file descriptors), the reply with the child's pid, and when the child ends its exit status
  (as ``Popen.returncode``: negative for a signal). A connection closed early kills its child; the server ends,
  killing its children, when its parent's pipe (its stdin) closes, and a child dies with the server
  (``PR_SET_PDEATHSIG``).

The tests of the command lines themselves (tests/sim/test_emulator_cli.py, the demo, the wall-time tests' bench
of startup) still start real interpreters.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import json
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

PRELOAD = ("sim.emulator.cli", "offboard.cli.main", "offboard.cli.fly", "offboard.flight.supervisor",
           "offboard.identification.identify")
"""Modules the server imports before it serves (the emulator's and the app's heavy imports)."""
SERVED = ("sim", "offboard.cli")
"""Modules a child may run as ``__main__``."""
ENV_SWITCH = "IDAPBC_TEST_PREFORK"  # "0": every start is an ordinary subprocess
_MAX_REQUEST = 1 << 20
_PR_SET_PDEATHSIG = 1


# ------------------------------------------------------------------------------------------------ the server
def _child(request: dict[str, Any], fds: list[int], listener: socket.socket, conns: list[socket.socket],
           wake: tuple[int, int]) -> None:
    """In the forked child: become ``python -m MODULE ARGS`` and never return."""
    code = 1
    try:
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
        listener.close()
        for c in conns:
            c.close()
        for fd in wake:
            os.close(fd)
        for i, fd in enumerate(fds):
            os.dup2(fd, i)
            if fd > 2:
                os.close(fd)
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        sys.argv = [request["module"], *request["args"]]
        import runpy

        try:
            runpy.run_module(request["module"], run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            if not isinstance(exc.code, int | None):
                print(exc.code, file=sys.stderr)
        import atexit

        atexit._run_exitfuncs()
    except BaseException:  # the child's own uncaught error, printed as Python would
        import traceback

        traceback.print_exc()
        code = 1
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code & 0xFF)


def _status(status: int) -> int:
    """``Popen.returncode`` of a ``waitpid`` status: the exit code, or minus the signal."""
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)


def serve(path: str) -> None:
    """Serve starts on the Unix socket ``path`` until stdin closes (the parent's end of the lifeline)."""
    for name in PRELOAD:
        __import__(name)
    import gc

    gc.collect()
    gc.freeze()  # the preloaded objects out of every child's collections: no scan of them, no copy of their pages
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(path)
    listener.listen(64)
    wake = os.pipe()
    os.set_blocking(wake[0], False)
    os.set_blocking(wake[1], False)
    signal.set_wakeup_fd(wake[1])
    signal.signal(signal.SIGCHLD, lambda *_: None)
    by_pid: dict[int, socket.socket] = {}
    by_conn: dict[socket.socket, int] = {}
    print("PREFORK READY", flush=True)
    stdin = sys.stdin.fileno()
    try:
        while True:
            ready, _, _ = select.select([listener, wake[0], stdin, *by_conn], [], [])
            if stdin in ready and not os.read(stdin, 4096):
                return  # the parent is gone
            if wake[0] in ready:
                with contextlib.suppress(BlockingIOError):
                    while os.read(wake[0], 4096):
                        pass
            while by_pid:  # reap every ended child, and tell its caller
                try:
                    pid, status = os.waitpid(-1, os.WNOHANG)
                except ChildProcessError:
                    break
                if pid == 0:
                    break
                conn = by_pid.pop(pid, None)
                if conn is not None:
                    by_conn.pop(conn, None)
                    with contextlib.suppress(OSError):
                        conn.sendall(json.dumps({"exit": _status(status)}).encode() + b"\n")
                    conn.close()
            for conn in [c for c in ready if isinstance(c, socket.socket) and c in by_conn]:
                # the caller said nothing after its request: data or EOF both mean it has gone
                pid = by_conn.pop(conn)
                by_pid.pop(pid, None)
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
                with contextlib.suppress(ChildProcessError):
                    os.waitpid(pid, 0)
                conn.close()
            if listener in ready:
                conn, _ = listener.accept()
                try:
                    msg, fds, _, _ = socket.recv_fds(conn, _MAX_REQUEST, 3)
                    request = json.loads(msg)
                    if len(fds) != 3 or request.get("module") not in SERVED:
                        raise ValueError(f"bad request {request!r} with {len(fds)} descriptors")
                except (OSError, ValueError) as exc:
                    with contextlib.suppress(OSError):
                        conn.sendall(json.dumps({"error": str(exc)}).encode() + b"\n")
                    conn.close()
                    continue
                pid = os.fork()
                if pid == 0:
                    _child(request, fds, listener, [*by_conn, conn], wake)
                for fd in fds:
                    os.close(fd)
                by_pid[pid] = conn
                by_conn[conn] = pid
                conn.sendall(json.dumps({"pid": pid}).encode() + b"\n")
    finally:
        for pid in by_pid:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        listener.close()
        with contextlib.suppress(OSError):
            os.unlink(path)
            os.rmdir(os.path.dirname(path))


# ------------------------------------------------------------------------------------------------ the client
class ForkedProcess:
    """A child of the fork server, with the part of :class:`asyncio.subprocess.Process` the tests use."""

    def __init__(self, pid: int, conn: socket.socket, stdout: asyncio.StreamReader | None,
                 stderr: asyncio.StreamReader | None, transports: list[asyncio.BaseTransport]) -> None:
        self.pid = pid
        self.returncode: int | None = None
        self.stdout = stdout
        self.stderr = stderr
        self._conn = conn
        self._transports = transports
        self._exit: asyncio.Future[int] | None = None

    async def wait(self) -> int:
        """The exit status (negative: the signal that ended it), once the child has ended."""
        if self.returncode is None:
            if self._exit is None:
                self._exit = asyncio.ensure_future(self._read_exit())
            self.returncode = await asyncio.shield(self._exit)
        return self.returncode

    async def _read_exit(self) -> int:
        reply = await _reply(self._conn)
        self._conn.close()
        if "exit" not in reply:
            raise RuntimeError(f"the fork server went away before child {self.pid} ended")
        return int(reply["exit"])

    async def communicate(self) -> tuple[bytes, bytes]:
        """(stdout, stderr) to the end, then the exit status in ``returncode``."""
        out, err = await asyncio.gather(_read_all(self.stdout), _read_all(self.stderr))
        await self.wait()
        for t in self._transports:
            t.close()
        return out, err

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


async def _read_all(reader: asyncio.StreamReader | None) -> bytes:
    return b"" if reader is None else await reader.read()


async def _reply(conn: socket.socket) -> dict[str, Any]:
    """The server's next JSON line on ``conn`` (non-blocking); ``{}`` if it closed the connection first."""
    loop = asyncio.get_running_loop()
    buf = b""
    while not buf.endswith(b"\n"):
        chunk = await loop.sock_recv(conn, 4096)
        if not chunk:
            return {}
        buf += chunk
    return json.loads(buf)


class _Server:
    """This process's fork server, started at the first :func:`spawn_module`."""

    _proc: subprocess.Popen[bytes] | None = None  # kept: its stdin is the server's lifeline
    _path: str | None = None
    _failed = False

    @classmethod
    def path(cls) -> str | None:
        """The server's socket, starting the server the first time; None if it could not start (said once)."""
        if cls._proc is None and not cls._failed:
            path = os.path.join(tempfile.mkdtemp(prefix="prefork-"), "sock")
            root = Path(__file__).resolve().parents[1]
            proc = subprocess.Popen([sys.executable, "-u", "-m", "tests.prefork", path], cwd=str(root),
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE)
            assert proc.stdout is not None
            line = proc.stdout.readline()
            if line.strip() == b"PREFORK READY":
                cls._proc, cls._path = proc, path
            else:
                proc.kill()
                cls._failed = True
                print(f"tests/prefork.py: the fork server did not start ({line!r}): ordinary subprocesses",
                      file=sys.stderr)
        return cls._path


async def spawn_module(module: str, args: Sequence[str], *, cwd: str | os.PathLike[str],
                       env: Mapping[str, str] | None = None, stdout: int | None = asyncio.subprocess.PIPE,
                       stderr: int | None = asyncio.subprocess.PIPE) -> ForkedProcess | asyncio.subprocess.Process:
    """``python -m MODULE ARGS`` in ``cwd`` with ``env`` (default: this process's), through the fork server.

    ``stdout`` and ``stderr`` are ``asyncio.subprocess.PIPE`` (a :class:`asyncio.StreamReader` on the result) or
    ``asyncio.subprocess.DEVNULL``. Falls back to :func:`asyncio.create_subprocess_exec` when the server is
    switched off (``IDAPBC_TEST_PREFORK=0``) or does not serve ``module``.
    """
    env = dict(os.environ if env is None else env)
    path = _Server.path() if os.environ.get(ENV_SWITCH, "1") != "0" and module in SERVED else None
    if path is None:
        return await asyncio.create_subprocess_exec(sys.executable, "-m", module, *args, cwd=str(cwd), env=env,
                                                    stdout=stdout, stderr=stderr)
    loop = asyncio.get_running_loop()
    mine: list[int] = []
    theirs: list[int] = [os.open(os.devnull, os.O_RDONLY)]
    readers: list[asyncio.StreamReader | None] = []
    transports: list[asyncio.BaseTransport] = []
    try:
        for want in (stdout, stderr):
            if want == asyncio.subprocess.PIPE:
                r, w = os.pipe()
                mine.append(r)
                theirs.append(w)
            else:
                theirs.append(os.open(os.devnull, os.O_WRONLY))
        conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        conn.connect(path)
        request = {"module": module, "args": list(args), "cwd": str(cwd), "env": env}
        socket.send_fds(conn, [json.dumps(request).encode()], theirs)
    finally:
        for fd in theirs:
            os.close(fd)
    conn.setblocking(False)
    reply = await _reply(conn)
    if "pid" not in reply:
        conn.close()
        for fd in mine:
            os.close(fd)
        raise RuntimeError(f"the fork server refused {module} {list(args)}: {reply.get('error', 'no reply')}")
    it = iter(mine)
    for want in (stdout, stderr):
        if want == asyncio.subprocess.PIPE:
            reader = asyncio.StreamReader(limit=2 ** 20)
            transport, _ = await loop.connect_read_pipe(lambda r=reader: asyncio.StreamReaderProtocol(r),
                                                        os.fdopen(next(it), "rb", 0))
            readers.append(reader)
            transports.append(transport)
        else:
            readers.append(None)
    return ForkedProcess(int(reply["pid"]), conn, readers[0], readers[1], transports)


if __name__ == "__main__":
    serve(sys.argv[1])
