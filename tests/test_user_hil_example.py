"""An example of a user's own hardware-in-the-loop-style test, with the fixtures
that installing quadswarm registers (sitl, companion, swarm, wait_for).

Against the bundled SITL:      pytest tests/test_user_hil_example.py
Against a real autopilot:      pytest tests/test_user_hil_example.py --autopilot-endpoint udpin:0.0.0.0:14540
(the SITL-only test is skipped then; the companion test flies the real vehicle: props off!)
"""

import pytest

HOVER = {
    "name": "my_hover_test",
    "frame": "ned",
    "vehicles": [{"id": "Q1", "start": [0.0, 0.0, 0.0], "goal": [0.0, 0.0, -3.0]}],
    "nsb": {"mode": "saturated"},
    "simulation": {"duration_s": 20.0},
    "success": {"goal_tolerance_m": 0.2},
}

pytestmark = pytest.mark.slow


def test_my_companion_takes_off_to_three_metres(sitl, companion, wait_for):
    sim = sitl(HOVER, speed=4.0)
    comp = companion(HOVER, "Q1", sim.endpoint("Q1"))
    ap = sim.autopilot("Q1")
    wait_for(lambda: ap.armed and ap.mode.name == "OFFBOARD", 30, "offboard and armed")
    # the simulator's truth: the vehicle climbs to 3 m and stays upright
    wait_for(lambda: sim.server.x[0, 2] < -2.8, 30, "the climb to 3 m")
    assert abs(sim.server.x[0, 3:6]).max() < 3.0
    assert "engaging" in comp.log()


def test_my_whole_mission_passes(swarm):
    summary = swarm(HOVER)
    assert summary["_exit_code"] == 0, summary["failures"]
    assert summary["vehicles"]["Q1"]["final_error_m"] < 0.2
