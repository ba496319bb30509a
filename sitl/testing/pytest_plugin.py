"""pytest plugin (registered by the package's ``pytest11`` entry point): fixtures
for hardware-in-the-loop-style tests over real processes and sockets.

Fixtures
    ``sitl``       start(mission) -> a running SITL (a :class:`SitlHandle`) on free loopback ports
    ``companion``  start(mission, vehicle, endpoint=None) -> a companion process
    ``swarm``      run(mission, *args) -> summary dict of ``quadswarm run``
    ``wait_for``   wait_for(condition, timeout_s, what): poll with a deadline, never sleep-and-hope;
                   on a timeout its message also says, for each companion and vehicle the test
                   started (``hil_diagnosis``), the companion's phase (what it waits for) and last
                   log lines, and the autopilot's state and last STATUSTEXTs (:mod:`sitl.testing.diagnose`)
    ``zenoh_partition`` cut(mission, vehicle, start_s, end_s) -> mission with that vehicle
                   cut off from its peers' states over Zenoh for the window
    ``mavlink_link`` start(sitl_handle, vehicle, Impairment(...)) -> a :class:`LinkProxy`
                   between that vehicle's SITL endpoint and a companion; connect the
                   companion to ``proxy_endpoint``

``mission`` is a path or an inline dict (the mission file's content).

    ``autopilot``  start(mission, vehicle="Q1", speed, link=None) -> a vehicle to fly, the
                   bundled SITL's or a real one, with a ground station's ``view`` of it
                   (:mod:`sitl.testing.hil`): tests written with it run on both

Option ``--autopilot-endpoint CONNECTION`` points ``companion`` at an external
autopilot (real HIL: a PX4 or ArduPilot on serial/UDP/TCP) instead of the SITL;
with ``--autopilot-watch CONNECTION`` (and ``--autopilot-sysid N``) the ``autopilot``
fixture watches it; tests that need the simulator's truth are skipped then.
"""

from __future__ import annotations

import copy
import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from sitl.ports import free_port_base  # noqa: F401  (re-exported for tests)
from sitl.testing import hil
from sitl.testing.diagnose import Diagnosis
from sitl.testing.handles import CompanionHandle, SitlHandle, mission_file, session_forks, wait_until
from sitl.testing.hil import autopilot  # noqa: F401  (the fixture, registered with this plugin)
from sitl.testing.link_proxy import Impairment, LinkProxy


def pytest_addoption(parser):
    group = parser.getgroup("quadswarm")
    group.addoption("--autopilot-endpoint", default=None, metavar="CONNECTION",
                    help="fly the companion fixture against this MAVLink endpoint (real HIL) "
                         "instead of the bundled SITL, e.g. udpin:0.0.0.0:14540 or /dev/ttyACM0")
    hil.add_options(group)


PROCESS_FIXTURES = {"sitl", "companion", "swarm", "mavlink_link", "autopilot"}


def pytest_configure(config):
    config.addinivalue_line("markers", "process: opens sockets or starts processes")


def pytest_collection_modifyitems(config, items):
    """A test using a fixture that opens sockets or starts processes is marked ``process``."""
    for item in items:
        if PROCESS_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker("process")


@pytest.fixture
def hil_diagnosis():
    """The companions and vehicle views this test started, for a failed wait to describe."""
    return Diagnosis()


@pytest.fixture
def wait_for(hil_diagnosis):
    def wait(condition, timeout_s: float, what: str = "the condition", poll=None):
        try:
            return wait_until(condition, timeout_s, what, poll)
        except AssertionError as exc:
            context = str(hil_diagnosis)
            if not context:
                raise
            raise AssertionError(f"{exc}\n{context}") from None
    return wait


@pytest.fixture
def sitl(request, tmp_path):
    if request.config.getoption("--autopilot-endpoint"):
        pytest.skip("--autopilot-endpoint given: the test flies a real autopilot, not the SITL")
    handles = []

    def start(mission, speed: float = 4.0, lockstep: bool = False, send_to_port=None) -> SitlHandle:
        """``send_to_port``: where vehicle 0's telemetry goes (a mavlink_link proxy), default its companion."""
        handle = SitlHandle(mission_file(mission, tmp_path), speed, lockstep, send_to_port)
        handles.append(handle)
        return handle

    yield start
    for h in handles:
        h.close()


@pytest.fixture
def companion(request, tmp_path, hil_diagnosis):
    external = request.config.getoption("--autopilot-endpoint")
    handles = []

    def start(mission, vehicle_id: str, endpoint: str | None = None, *extra) -> CompanionHandle:
        path = mission_file(mission, tmp_path)
        target = endpoint or external  # a given endpoint (a proxy's, the autopilot fixture's) wins
        if target is None:
            raise ValueError("give the endpoint (e.g. sitl_handle.endpoint(vehicle)) or --autopilot-endpoint")
        extra = (*extra, *shlex.split(request.config.getoption("--companion-args")))
        handle = CompanionHandle(path, vehicle_id, target, tmp_path / f"companion_{vehicle_id}.log", extra,
                                 forks=session_forks(path))
        handles.append(handle)
        hil_diagnosis.companions.append(handle)
        return handle

    yield start
    for h in handles:
        h.stop()


@pytest.fixture
def swarm(request, tmp_path):
    if request.config.getoption("--autopilot-endpoint"):
        pytest.skip("--autopilot-endpoint given: whole SITL missions are not flown")

    def run(mission, *args, timeout_s: float = 600.0) -> dict:
        out = tmp_path / f"run_{len(list(tmp_path.glob('run_*')))}"
        r = subprocess.run([sys.executable, "-m", "sitl", "run", str(mission_file(mission, tmp_path)),
                            "--out", str(out), "--port-base", str(free_port_base()), "--quiet", *args],
                           capture_output=True, text=True, timeout=timeout_s)
        summary_path = out / "summary.json"
        if not summary_path.exists():
            raise AssertionError(f"quadswarm run wrote no summary (exit {r.returncode}): {r.stderr[-2000:]}")
        summary = json.loads(summary_path.read_text())
        summary["_exit_code"], summary["_out"] = r.returncode, str(out)
        return summary

    return run


@pytest.fixture
def zenoh_partition():
    """cut(mission, vehicle, start_s, end_s=None) -> the mission as a dict with a
    ``zenoh_partition`` fault: from start_s to end_s of mission time, that vehicle's
    companion neither sends nor receives peer states. Fly it with ``swarm``."""
    def cut(mission, vehicle: str, start_s: float, end_s: float | None = None) -> dict:
        data = copy.deepcopy(mission) if isinstance(mission, dict) else \
            yaml.safe_load(Path(mission).read_text(encoding="utf-8"))
        fault = {"type": "zenoh_partition", "vehicles": [vehicle], "start_s": float(start_s)}
        if end_s is not None:
            fault["end_s"] = float(end_s)
        data.setdefault("faults", []).append(fault)
        return data
    return cut


@pytest.fixture
def mavlink_link():
    """start(companion_port, Impairment) -> (LinkProxy, proxy_port): start the SITL with
    ``send_to_port=proxy_port`` and the companion on ``udpin:127.0.0.1:<companion_port>``."""
    proxies = []

    def start(companion_port: int, impairment: Impairment | None = None, seed: int = 0):
        port = free_port_base()
        proxy = LinkProxy(port, companion_port, impairment=impairment or Impairment(), seed=seed)
        proxies.append(proxy)
        return proxy, port

    yield start
    for p in proxies:
        p.close()
