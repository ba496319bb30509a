"""The paper's own results, reproduced in-process (the golden reference)."""

import numpy as np
import pytest
import yaml
from conftest import MISSIONS

from sitl.mission import load_mission, parse_mission
from sitl.runner.inproc import run_inproc
from sitl.runner.summary import summarize

pytestmark = pytest.mark.slow


def _run(name, duration_s=None):
    """The mission file in-process, or with its ``duration_s`` replaced."""
    if duration_s is None:
        mission = load_mission(MISSIONS / f"{name}.yaml")
    else:
        data = yaml.safe_load((MISSIONS / f"{name}.yaml").read_text())
        data["duration_s"] = duration_s
        mission = parse_mission(data, f"{name}.yaml", MISSIONS)
    result = run_inproc(mission)
    return mission, result, summarize(mission, result.series, "inproc", result.wall_time_s)


def test_circle_section_4_1():
    mission, result, s = _run("paper_circle")
    q1 = s["vehicles"]["Q1"]
    assert s["passed"], s["failures"]
    assert q1["max_tracking_error_after_m"] < 0.05  # once converged
    assert 0 < q1["min_thrust_n"] and q1["max_thrust_n"] < mission.airframe.max_total_thrust
    assert q1["max_tilt_deg"] < 30
    assert q1["final_body_rate_rad_s"] < 0.01
    # Fig. 3: the velocity error sits in saturation, constant, while the
    # position error is large, then both go to zero
    t, S = result.series["t"], result.series
    v_d = np.array([mission.vehicles[0].reference(tk)[1] for tk in t])
    e2_north = S["v_o"][:, 0, 0] - v_d[:, 0]
    held = (t > 3) & (t < 55)
    assert e2_north[held].min() > 0.5 and np.ptp(e2_north[held]) < 0.02 * e2_north[held].mean()
    assert abs(e2_north[-1]) < 1e-3


def test_reconfiguration_section_6(reconfiguration_inproc):
    _, _, s = reconfiguration_inproc  # the session's run, also read by the MAVLink + Zenoh test
    assert s["passed"], s["failures"]
    for vid, v in s["vehicles"].items():
        assert v["final_error_m"] < 0.2, vid
    for name, pair in s["pairs"].items():
        if name == "Q1-Q2":
            assert pair["initial_distance_m"] == pytest.approx(5.0)
            assert pair["min_distance_m"] >= 5.0 - 0.05
        else:
            assert pair["min_distance_m"] >= 9.0, name


def test_static_obstacle_saturated_vs_regular_fig_7():
    _, _, sat = _run("paper_static_obstacle")
    _, _, reg = _run("paper_static_obstacle_regular")
    assert sat["passed"] and reg["passed"], (sat["failures"], reg["failures"])
    assert sat["obstacles"]["O1"]["min_distance_m"] >= 9.3
    assert reg["obstacles"]["O1"]["min_distance_m"] <= 5.0


def test_velocity_aware_sphere_fixes_the_regular_nsb():
    _, _, s = _run("paper_static_obstacle_regular_velsphere")
    assert s["passed"], s["failures"]
    assert s["obstacles"]["O1"]["min_distance_m"] >= 9.0  # the paper's regular NSB: 3.5 m


# the velocity-aware sphere's own rule: test_velocity_aware_sphere_fixes_the_regular_nsb (default suite)
@pytest.mark.parametrize("name,fraction", [("swarm16_crossing", 0.6),
                                           pytest.param("swarm16_crossing_velsphere", 0.9,
                                                        marks=pytest.mark.extended)])
def test_sixteen_vehicle_antipodal_swap(name, fraction):
    # in-process every vehicle is at its goal by 107 s (111 s with the velocity-aware sphere): 130 s
    # hold the whole swap, the files' 200 s and 150 s leave room for MAVLink + Zenoh runs
    mission, _, s = _run(name, duration_s=130.0)
    assert s["passed"], s["failures"]
    assert all(v["final_error_m"] < 0.5 for v in s["vehicles"].values())
    d = mission.spec.nsb.d_m
    assert min(p["min_distance_m"] for p in s["pairs"].values()) >= fraction * d
