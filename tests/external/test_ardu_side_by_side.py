"""Issue 25's ArduCopter side-by-side (opt-in): the two pymavlink scripts a user writes first
against ArduCopter (tests/external/ardu_scripts.py: GUIDED take-off + velocity, a 3-waypoint
AUTO mission) flown on a real ArduCopter SITL, judged by its EKF's LOCAL_POSITION_NED, and on the
bundled ``quadswarm sitl`` (ardupilot personality, arducopter_sitl_quad) at --speed 1 and 5;
each phase within 20 % or 0.3 m of the real one, times within 20 %, the path within 0.5 m RMS,
every flight landed and disarmed:

    python -m pytest tests/external/test_ardu_side_by_side.py -s \\
        --arducopter-sitl ~/.cache/quadswarm/ardupilot/build/sitl/bin/arducopter --sitl-instance 7
"""

import subprocess
import sys

import pytest
from ardu_scripts import PHASES, SCRIPTS
from real_sitl import variant
from side_by_side import compare, table

SITL_PORT = 15757  # the bundled SITL's offboard port here (beside the real one's TCP 5760+10N)
ARDUPILOT = {"autopilot": "ardupilot", "airframe": {"name": "arducopter_sitl_quad"}}


def _bundled(script: str, speed: float, tmp_path):
    mission = variant(tmp_path, "arducopter_sitl_goal.yaml", sitl=ARDUPILOT)
    log = open(tmp_path / f"sitl_{speed:g}.log", "w", encoding="utf-8")
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "sitl", str(mission), "--speed", str(speed),
                             "--port-base", str(SITL_PORT), "--gcs-port-base", "19580"],
                            stdout=log, stderr=subprocess.STDOUT)
    try:
        return SCRIPTS[script](f"udpin:127.0.0.1:{SITL_PORT}", speed)
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        log.close()


@pytest.mark.parametrize("script", list(SCRIPTS))
def test_the_bundled_sitl_flies_as_real_arducopter(arducopter_sitl, script, tmp_path):
    real = SCRIPTS[script](arducopter_sitl.connection, 1.0)
    arducopter_sitl.stop()  # one real-time flight at a time
    print("\nreal ArduCopter STATUSTEXT: " + "; ".join(f"{t:.1f} {x}" for t, x in real.texts if "EKF" in x))
    sims = {f"SITL x{s:g}": _bundled(script, s, tmp_path) for s in (1.0, 5.0)}
    rows, misses = compare(real, sims, PHASES)
    print(f"\n{script}\n" + table(rows, ["real (EKF3)", *sims]))
    assert not misses, misses
