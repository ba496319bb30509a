"""Companion processes forked from one warm process: ``python -m sitl.runner.forkserver``.

A companion process spends about 2 CPU-seconds before it speaks: its imports (pydantic's
schema, pymavlink's dialect, numpy, numba: about 1 s) and loading the control step's kernel
from numba's cache (about 0.6 s). A runner that starts N of them at once on two cores pays
that N times side by side. The fork server pays it once: it imports the companion's modules
and loads the kernel (the runner's "compile ahead"), then forks each companion from itself.
Each child is still its own process with its own sockets, log file, signal handlers and
exit code, running the same entry point (``runpy``, as ``python -m MODULE ARGS``); only
the start-up is shared. A deployment runs ``python -m companion`` (systemd), not this.

Protocol on the server's stdin/stdout, one JSON object a line: the runner sends
``{"module": M, "argv": [...], "log": FILE or null, "cwd": DIR, "env": {...}}`` (the
child runs in the sender's directory and environment, as a ``Popen`` child would); the server answers ``{"pid": P}``
(or ``{"error": text}``) and, whenever a child ends, ``{"exit": P, "code": C}`` (C as
``Popen.returncode``: negative for a signal). The server ignores SIGINT (a Ctrl-C is for
the companions: each lands or holds by its own rule) and ends once its stdin is closed and
every child has ended.
"""

from __future__ import annotations

import atexit
import gc
import json
import os
import runpy
import select
import signal
import subprocess
import sys
import time
import traceback

import setproctitle


class ForkedProcess:
    """One forked companion: the part of :class:`subprocess.Popen` the runner uses."""

    def __init__(self, server: ForkServer, pid: int, args):
        self.server, self.pid, self.args = server, pid, args
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self.server.pump(0.0)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(self.args, timeout)
            if not self.server.pump(0.5 if left is None else min(left, 0.5)) and not self.server.alive():
                self.returncode = self._reap_orphan()
                if self.returncode is None:  # the server is gone and cannot say: look again shortly
                    time.sleep(0.05)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def _reap_orphan(self) -> int:
        """The server is gone before reporting this child: it is no longer running (-9 if unknown)."""
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return -signal.SIGKILL
        return None  # type: ignore[return-value] - still running: keep waiting


class ForkServer:
    """The runner's side: start the server (``warm``: a mission file whose control step it
    loads before the first fork), ``spawn`` companions from it, ``close`` it."""

    def __init__(self, warm=None):
        cmd = [sys.executable, "-m", "sitl.runner.forkserver"] + ([] if warm is None else [str(warm)])
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None, bufsize=0)
        self.children: dict[int, ForkedProcess] = {}
        self._buf = b""
        self._replies: list[dict] = []
        self._early: dict[int, int] = {}  # exits read before their child was handed out (pid -> code)

    def spawn(self, module: str, argv, log=None) -> ForkedProcess:
        """Fork ``python -m module *argv`` (stdout and stderr to ``log``, else discarded)."""
        req = {"module": module, "argv": [str(a) for a in argv], "log": None if log is None else str(log),
               "cwd": os.getcwd(), "env": dict(os.environ)}  # as Popen would: this process's, now
        try:
            self.proc.stdin.write((json.dumps(req) + "\n").encode())
        except (BrokenPipeError, OSError):
            raise OSError(f"the fork server ended (code {self.proc.poll()})") from None
        deadline = time.monotonic() + 30.0
        while not self._replies:
            if not self.pump(1.0) and (self.proc.poll() is not None or time.monotonic() > deadline):
                raise OSError(f"the fork server did not answer (code {self.proc.poll()})")
        reply = self._replies.pop(0)
        if "pid" not in reply:
            raise OSError(f"the fork server could not start {module}: {reply.get('error')}")
        child = ForkedProcess(self, reply["pid"], [sys.executable, "-m", module, *req["argv"]])
        self.children[child.pid] = child
        child.returncode = self._early.pop(child.pid, None)  # it may have ended in the same read
        return child

    def alive(self) -> bool:
        return self.proc.poll() is None

    def pump(self, timeout: float) -> bool:
        """Read what the server said within ``timeout`` s; whether anything came."""
        out = self.proc.stdout
        ready, _, _ = select.select([out], [], [], max(0.0, timeout))
        if not ready:
            return False
        data = os.read(out.fileno(), 65536)
        if not data:
            return False
        self._buf += data
        *lines, self._buf = self._buf.split(b"\n")
        for line in lines:
            msg = json.loads(line)
            if "exit" in msg:
                child = self.children.get(msg["exit"])
                if child is not None:
                    child.returncode = int(msg["code"])
                else:
                    self._early[int(msg["exit"])] = int(msg["code"])
            else:
                self._replies.append(msg)
        return True

    def close(self) -> None:
        """No more children: the server ends once those running have ended."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass


# -- the server --------------------------------------------------------------------------


def _child(req: dict, keep: tuple[int, ...]) -> None:
    """In the forked child: become ``python -m module *argv`` and never return."""
    code = 1
    try:
        signal.set_wakeup_fd(-1)
        for s in (signal.SIGCHLD, signal.SIGTERM):
            signal.signal(s, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        for fd in keep:  # the server's wake-up pipe (its stdin and stdout are replaced below)
            os.close(fd)
        null = os.open(os.devnull, os.O_RDWR)
        out = null if req.get("log") is None else os.open(req["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(null, 0)
        os.dup2(out, 1)
        os.dup2(out, 2)
        for fd in {null, out}:
            os.close(fd)
        # named as `python -m MODULE ARGS` in ps, top and pkill -f, not as this server (before the
        # environment changes: the title takes the room the original environment had)
        setproctitle.setproctitle(" ".join([sys.executable, "-m", req["module"], *req["argv"]]))
        if "env" in req:
            os.environ.clear()
            os.environ.update(req["env"])
        if "cwd" in req:
            os.chdir(req["cwd"])
        sys.argv = [req["module"], *req["argv"]]
        try:
            runpy.run_module(req["module"], run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as e:
            if e.code is None or isinstance(e.code, int):
                code = e.code or 0
            else:
                print(e.code, file=sys.stderr)
                code = 1
        except BaseException:  # noqa: BLE001 - as the interpreter would: the traceback, code 1
            traceback.print_exc()
    finally:
        try:
            atexit._run_exitfuncs()
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _warm(mission_file: str | None) -> None:
    """Import what a companion imports and load the control step's kernel."""
    # lazy: the point of this process; the runner that imports this module for ForkServer needs none of it
    from companion.lib.mavlink.lean import skip_mavlink1_dialect
    skip_mavlink1_dialect()  # before pymavlink: as companion/__main__.py
    # lazy: what every child would import (as above)
    import companion.runtime.cli  # noqa: F401
    # lazy: a host of K companions' modules (as above)
    import sitl.hosting.host  # noqa: F401
    if mission_file is not None:
        # lazy: as above
        from companion.core.step import compile_ahead
        # lazy: as above
        from companion.lib.mission import load_mission
        mission = load_mission(mission_file)
        if mission.flight.companion.control_step != "numpy":
            compile_ahead(mission)
    gc.collect()
    gc.freeze()  # what the children share stays out of their collections (and their pages shared)


def serve(mission_file: str | None = None) -> int:
    setproctitle.setproctitle(" ".join(sys.orig_argv))  # its own title: the room for its children's
    try:
        _warm(mission_file)
    except Exception as exc:  # noqa: BLE001 - unwarmed, each child loads what it needs itself
        print(f"fork server: start-up not preloaded ({type(exc).__name__}: {exc})", file=sys.stderr)
    inp, out = sys.stdin.fileno(), sys.stdout.fileno()
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    running: set[int] = set()
    buf, open_ = b"", True

    def say(msg: dict) -> None:
        try:
            os.write(out, (json.dumps(msg) + "\n").encode())
        except OSError:
            pass  # the runner is gone: its children fly on by their own rules

    while open_ or running:
        ready, _, _ = select.select([inp, wake_r] if open_ else [wake_r], [], [], 1.0)
        if wake_r in ready:
            os.read(wake_r, 4096)
        while running:
            pid, status = os.waitpid(-1, os.WNOHANG)
            if pid == 0:
                break
            running.discard(pid)
            say({"exit": pid, "code": os.waitstatus_to_exitcode(status)})
        if open_ and inp in ready:
            data = os.read(inp, 65536)
            if not data:
                open_ = False
                continue
            buf += data
            *lines, buf = buf.split(b"\n")
            for line in lines:
                try:
                    req = json.loads(line)
                    pid = os.fork()
                except Exception as exc:  # noqa: BLE001 - a bad request or no fork: said, not fatal
                    say({"error": f"{type(exc).__name__}: {exc}"})
                    continue
                if pid == 0:
                    _child(req, (wake_r, wake_w))
                running.add(pid)
                say({"pid": pid})
    return 0


if __name__ == "__main__":
    sys.exit(serve(sys.argv[1] if len(sys.argv) > 1 else None))
