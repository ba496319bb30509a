"""What the plugin's fixtures hand out: a SITL in a thread, a companion process, and
the one deadline-bound wait every test uses (never sleep-and-hope)."""

from __future__ import annotations

import atexit
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml

from sitl.mavlink.server import SitlServer
from sitl.mission import load_mission
from sitl.ports import free_port_base
from sitl.runner.forkserver import ForkServer


def wait_until(condition, timeout_s: float, what: str = "the condition", poll=None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        (poll or (lambda: time.sleep(0.01)))()
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def as_in_a_terminal() -> None:
    """``Popen(preexec_fn=...)`` for a child you will Ctrl-C: SIGINT acts as in a
    foreground terminal. A shell's background job (how CI or a script may start
    pytest) has SIGINT ignored, and children inherit that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def mission_file(mission, tmp_path: Path) -> Path:
    if isinstance(mission, dict):
        path = tmp_path / f"mission_{len(list(tmp_path.glob('mission_*.yaml')))}.yaml"
        path.write_text(yaml.safe_dump(mission), encoding="utf-8")
        return path
    return Path(mission)


class SitlHandle:
    """A SITL server running in a thread; ``server`` exposes the simulator's truth."""

    def __init__(self, mission_path: Path, speed: float, lockstep: bool, offboard_port_base=None):
        self.mission_path = mission_path
        self.mission = load_mission(mission_path)
        self.port_base = free_port_base()
        self.server = SitlServer(self.mission, speed=speed, lockstep=lockstep,
                                 offboard_port_base=offboard_port_base or self.port_base,
                                 local_port_base=self.port_base + 40)
        self.server.mission_t0 = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.server.run, kwargs={"stop": self._stop.is_set},
                                        daemon=True)
        self._thread.start()

    def endpoint(self, vehicle_id: str) -> str:
        """The connection string a companion of this vehicle listens on."""
        return f"udpin:127.0.0.1:{self.port_base + self.mission.vehicle(vehicle_id).index}"

    def autopilot(self, vehicle_id: str):
        return self.server.autopilots[self.mission.vehicle(vehicle_id).index]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.server.close()


_SESSION: dict = {"forks": None}


def session_forks(mission_path) -> ForkServer:
    """This process's fork server for companion handles (started with the first mission, whose
    control step it loads): each companion is forked from it instead of importing and loading
    for about 2 CPU-seconds of its own. Closed when this process exits."""
    forks = _SESSION["forks"]
    if forks is None or not forks.alive():
        forks = _SESSION["forks"] = ForkServer(warm=mission_path)
        atexit.register(forks.close)
    return forks


class CompanionHandle:
    """``python -m companion`` for one vehicle, its output in ``log_path``; ``forks``: a
    :class:`ForkServer` to fork it from (None: a process started afresh, e.g. inside a
    network namespace the caller has entered)."""

    def __init__(self, mission_path: Path, vehicle_id: str, endpoint: str, log_path: Path, extra=(),
                 forks: ForkServer | None = None):
        self.log_path, self.vehicle_id = log_path, vehicle_id
        self._log = open(log_path, "w+", encoding="utf-8")
        args = ["--mission", str(mission_path), "--vehicle", vehicle_id, "--mavlink", endpoint, *extra]
        if forks is not None:
            self.proc = forks.spawn("companion", args, log_path)
        else:
            self.proc = subprocess.Popen([sys.executable, "-m", "companion", *args], stdout=self._log,
                                         stderr=self._log)

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text(encoding="utf-8")

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode
