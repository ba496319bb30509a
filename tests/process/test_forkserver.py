"""The runner's fork server: companions forked from one warm process behave as processes of their own."""

import signal
import subprocess
from pathlib import Path

import pytest

from sitl.runner.forkserver import ForkServer
from sitl.testing.handles import wait_until

pytestmark = pytest.mark.process
MISSION = "mission_configs/paper_reconfiguration.yaml"
ROOT = Path(__file__).resolve().parents[2]


def test_a_forked_companion_has_its_own_exit_code_log_and_signals(tmp_path, monkeypatch):
    forks = ForkServer()
    try:
        monkeypatch.chdir(tmp_path)  # a child runs where its sender is now, as a Popen child would
        (tmp_path / "in.json").write_text('{"a": 1}')
        assert forks.spawn("json.tool", ["in.json", "out.json"]).wait(timeout=30) == 0
        assert (tmp_path / "out.json").read_text().split() == ["{", '"a":', "1", "}"]
        monkeypatch.chdir(ROOT)
        bad = forks.spawn("companion", ["--mission", tmp_path / "none.yaml", "--vehicle", "Q1",
                                        "--mavlink", "udpin:127.0.0.1:1"], tmp_path / "bad.log")
        assert bad.wait(timeout=30) == 2  # bad input, as `python -m companion` exits
        assert "none.yaml" in (tmp_path / "bad.log").read_text()
        # a companion waiting for an autopilot that never comes: signals reach it, not the server
        waiting = [forks.spawn("companion", ["--mission", MISSION, "--vehicle", vid, "--mavlink",
                                             f"udpin:127.0.0.1:{0}", "--heartbeat-timeout", "60"],
                               tmp_path / f"{vid}.log") for vid in ("Q1", "Q2")]
        assert len({w.pid for w in waiting} | {bad.pid}) == 3
        # as ps, top and pkill -f name it: the companion, not the server it was forked from
        def title():
            return open(f"/proc/{waiting[0].pid}/cmdline", "rb").read().replace(b"\0", b" ").decode()
        wait_until(lambda: f"-m companion --mission {MISSION} --vehicle Q1" in title(), 10, "the companion's title")
        with pytest.raises(subprocess.TimeoutExpired):
            waiting[0].wait(timeout=0.5)
        forks.proc.send_signal(signal.SIGINT)  # a Ctrl-C for the server is ignored
        waiting[0].kill()
        assert waiting[0].wait(timeout=10) == -signal.SIGKILL
        assert waiting[1].poll() is None and forks.alive()
        waiting[1].terminate()  # its own SIGTERM handler: it stops waiting for an autopilot, says so
        assert waiting[1].wait(timeout=10) == 3  # no autopilot
        assert "s without an autopilot heartbeat" in (tmp_path / "Q2.log").read_text()
    finally:
        forks.close()
    assert forks.proc.wait(timeout=10) == 0  # its stdin closed and no child left: the server ends


def test_an_exit_read_with_its_childs_pid_is_not_lost():
    """A child that ends at once: its exit may come in the same read as its pid (before the
    runner has its handle); the handle still gets its code."""
    import os

    class FakeServerProcess:  # the server's pipes, its answers already written
        def __init__(self):
            r_in, self._w_in = os.pipe()
            self.stdin = os.fdopen(self._w_in, "wb", buffering=0)
            self._r_in = r_in
            r_out, w_out = os.pipe()
            os.write(w_out, b'{"pid": 4242}\n{"exit": 4242, "code": 2}\n')
            self.stdout = os.fdopen(r_out, "rb", buffering=0)

        def poll(self):
            return None

    forks = ForkServer.__new__(ForkServer)
    forks.proc, forks.children, forks._buf, forks._replies, forks._early = FakeServerProcess(), {}, b"", [], {}
    child = forks.spawn("companion", ["--help"])
    assert child.pid == 4242 and child.poll() == 2
