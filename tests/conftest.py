"""Shared fixtures: the airframe and controller model of the paper missions."""

from pathlib import Path

import numpy as np
import pytest
from _pytest.runner import runtestprotocol

from companion.control.saturated import ControllerModel
from companion.lib.mission import load_airframe

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "mission_configs"


@pytest.fixture
def airframe():
    return load_airframe("hummingbird")


@pytest.fixture
def model(airframe):
    return ControllerModel(mass=airframe.mass, inertia=airframe.inertia, damping=airframe.damping,
                           delta=-0.1, kp=2.0, kd=np.array([2.5, 2.5, 2.5]))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def reconfiguration_inproc():
    """The paper's reconfiguration (Section 6) as shipped, 150 s in-process: (mission, result,
    summary), flown once a session and read by Section 6's test and by the MAVLink + Zenoh run's
    comparison."""
    from sitl.mission import load_mission  # lazy: only the tests that read this run import the SITL
    from sitl.runner.inproc import run_inproc
    from sitl.runner.summary import summarize
    mission = load_mission(MISSIONS / "paper_reconfiguration.yaml")
    result = run_inproc(mission)
    return mission, result, summarize(mission, result.series, "inproc", result.wall_time_s)


def pytest_addoption(parser):
    """Opt-in tests against the real SITLs (tests/external/): where each one is; and the
    extended demonstrations."""
    parser.addoption("--extended", action="store_true",
                     help="also run the tests marked extended: long demonstrations whose rule a shorter test "
                          "of the default suite holds too (README: the suite's time)")
    group = parser.getgroup("real SITLs", "tests/external/: fly the shipped missions on real autopilot SITLs")
    group.addoption("--px4-sih", default=None, metavar="PATH",
                    help="PX4 SIH: a launcher (run as PATH INSTANCE) or a px4_sitl_sih build directory")
    group.addoption("--arducopter-sitl", default=None, metavar="PATH",
                    help="ArduCopter SITL: a launcher (run as PATH INSTANCE) or the arducopter binary")
    parser.addoption("--hosts-flights", action="store_true",
                     help="tests/hosts: also fly the real-time swarm across the namespace hosts (opt-in)")
    group.addoption("--sitl-instance", type=int, default=5, metavar="N",
                    help="instance number of the real SITLs (ports 14540+N, tcp 5760+10N; default 5)")


# -- realtime: a test whose bound holds in wall time (a host's load can break it) is rerun once ---------

REALTIME_RERUNS = 1
_RERUNS = pytest.StashKey[list]()  # [nodeid, the first failure's message, the rerun's outcome]


def pytest_runtest_protocol(item, nextitem):
    """A ``realtime`` test whose call failed runs once more, with fresh function fixtures: its
    second outcome is the test's. The first failure is not hidden: its message is in the
    terminal summary ("realtime reruns") and its text in the final report's sections."""
    if item.get_closest_marker("realtime") is None:
        return None
    hook = item.ihook
    hook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
    reports = runtestprotocol(item, nextitem=nextitem, log=False)
    for attempt in range(REALTIME_RERUNS):
        call = next((r for r in reports if r.when == "call"), None)
        if call is None or not call.failed:  # passed, skipped, or an error in setup: as it is
            break
        first = call.longreprtext
        crash = getattr(call.longrepr, "reprcrash", None)
        why = (crash.message if crash is not None else first).strip().splitlines() or ["?"]
        item.config.stash.setdefault(_RERUNS, []).append([item.nodeid, why[0][:200], None])
        reports = runtestprotocol(item, nextitem=nextitem, log=False)
        for r in reports:
            if r.when == "call":
                r.sections.append((f"{RERUN_SECTION}{attempt + 1} failed, rerun once", first))
                item.config.stash[_RERUNS][-1][2] = r.outcome
    for r in reports:
        hook.pytest_runtest_logreport(report=r)
    hook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
    return True


RERUN_SECTION = "realtime: run "


def pytest_runtest_logreport(report):
    """Under pytest-xdist the reruns happen in the workers: the controller learns of them from
    the reports' sections (which travel with the reports)."""
    if report.when != "call":
        return
    for name, text in report.sections:
        if name.startswith(RERUN_SECTION):
            lines = text.strip().splitlines() or ["?"]
            why = next((line[1:].strip() for line in lines if line.startswith("E ")), lines[-1])
            _CONTROLLER_RERUNS.append([report.nodeid, why[:200], report.outcome])


_CONTROLLER_RERUNS: list = []


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    reruns = config.stash.get(_RERUNS, []) or _CONTROLLER_RERUNS
    if reruns:
        terminalreporter.section("realtime reruns")
        for nodeid, why, outcome in reruns:
            terminalreporter.write_line(f"{nodeid}: failed its first run ({why}); rerun once: {outcome}")


# Fixtures that fly a run once and share it (session or module scope): under pytest-xdist
# (-n N --dist loadgroup) the tests reading one stay on one worker, so it is flown once.
SHARED_RUNS = ("reconfiguration_12s", "ardupilot_hop", "reconfiguration_inproc")
# The HIL example (the file users copy, so it carries no marker of this project's own) flies the
# bundled SITL free-running at 2-4x: its deadlines are wall time, and a loaded host can break them
# (a fresh-venv run here: offboard lost at 4x while the other worker compiled; PX4 fell back to POSCTL).
REALTIME_FILES = ("test_user_hil_example.py",)


def pytest_collection_modifyitems(config, items):
    """``extended`` tests run with --extended (or -m extended); each names the shorter test of the
    default suite that holds its rule. Tests sharing a run are grouped for pytest-xdist."""
    for item in items:
        shared = [name for name in SHARED_RUNS if name in getattr(item, "fixturenames", ())]
        if shared:
            item.add_marker(pytest.mark.xdist_group(shared[0]))
        if Path(str(item.fspath)).name in REALTIME_FILES:
            item.add_marker(pytest.mark.realtime)
    if config.getoption("--extended") or "extended" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="extended: a long demonstration, run with --extended")
    for item in items:
        if item.get_closest_marker("extended") is not None:
            item.add_marker(skip)
