"""The geofence's must-shows: a mission whose goal lies outside is refused by ``quadswarm
validate`` in one line; a trajectory that runs into the fence is flown with its reference held
inside (the vehicle's deepest excursion past the shrunk fence within the margin); a gust that
pushes a vehicle past ``breach_m`` over MAVLink: the companion takes the fence action (land),
exits 1, and the summary says so."""

import json

import pytest
import yaml
from harness import mission_port_base, quadswarm

from sitl.mission import parse_mission
from sitl.runner.inproc import run_inproc
from sitl.runner.summary import summarize

FENCE = {"box": {"min": [-5.0, -5.0], "max": [5.0, 5.0]}, "ceiling_m": 10.0, "margin_m": 1.0, "breach_m": 0.5}


def _write(tmp_path, name, data) -> str:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return str(path)


@pytest.mark.process
def test_validate_refuses_a_goal_outside_the_fence_in_one_line(tmp_path):
    data = {"name": "fence_goal", "frame": "enu", "duration_s": 10.0, "fence": FENCE,
            "vehicles": [{"id": "A", "start": [0, 0, 0], "goal": [2, 0, 4]},
                         {"id": "B", "start": [1, 0, 0], "goal": [1, 9, 4]}]}
    r = quadswarm("validate", _write(tmp_path, "out", data), timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "vehicles[1] (B).goal: [1.0, 9.0, 4.0] is 4.00 m outside the fence" in lines[0], lines[0]
    data["vehicles"][1]["goal"] = [1, 3, 4]
    r = quadswarm("validate", _write(tmp_path, "in", data), timeout=60)
    assert r.returncode == 0 and "ok (fence_goal" in r.stdout, r.stderr


def _circle(fence):
    return parse_mission({
        "name": "fence_circle", "frame": "ned", "duration_s": 25.0, **({"fence": fence} if fence else {}),
        "vehicles": [{"id": "Q1", "start": [0.0, 0.0, 0.0],
                      "trajectory": {"type": "circle", "center": [0.0, 0.0, -5.0], "radius_m": 6.0,
                                     "angular_rate_rad_s": 0.3}}],
        "simulation": {"physics_rate_hz": 500, "log_rate_hz": 50}})


@pytest.mark.slow
def test_a_circle_larger_than_the_fence_is_flown_inside_it():
    """The circle (r 6 m) runs 1 m past the fence (±5 m) for most of each turn: the reference
    is held 1 m inside it, and the vehicle never goes past the fence (its excursion past the
    shrunk fence within the margin). Without the fence the same flight leaves it by ~1 m."""
    fenced = _circle(FENCE)
    s = summarize(fenced, run_inproc(fenced).series, "inproc", 1.0)
    fig = s["fence"]["Q1"]
    assert fig["breach"] is None and fig["closest_m"] > 0.0, fig
    assert fig["max_excursion_past_margin_m"] <= FENCE["margin_m"], fig
    free = _circle(None)
    p_c = run_inproc(free).series["p_c"][:, 0]
    fence = fenced.vehicles[0].fence
    assert fence.signed_distances(p_c).min() < -0.8  # the unfenced flight leaves the fence


@pytest.mark.process
@pytest.mark.slow
def test_a_gust_past_breach_m_lands_the_vehicle_and_the_summary_says_so(tmp_path):
    # fresh-venv CI runs twice saw no breach: on a cold numba cache the SITL compiled a new kernel
    # type the moment the gust began (a read-only force array), 4 s of lockstep, and the companion
    # exited "autopilot lost" (test_inner_loop.py holds the fix)
    data = {"name": "fence_gust", "frame": "ned", "duration_s": 16.0,
            "fence": {**FENCE, "action": "land"},
            "vehicles": [{"id": "Q1", "start": [0.0, 0.0, 0.0], "goal": [3.5, 0.0, -5.0]}],
            "faults": [{"type": "gust", "start_s": 8.0, "end_s": 11.0, "force_n": [4.0, 0.0, 0.0]}],
            "simulation": {"physics_rate_hz": 500, "log_rate_hz": 50},
            "success": {"goal_tolerance_m": None}}
    mission = _write(tmp_path, "gust", data)
    assert quadswarm("validate", mission, timeout=60).returncode == 0
    r = quadswarm("run", mission, "--out", tmp_path / "run", "--port-base", mission_port_base(data), "--quiet",
                  timeout=300)
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert r.returncode == 1, r.stderr[-2000:]
    breach = s["fence"]["Q1"]["breach"]
    assert breach is not None and 8.0 < breach["t_s"] < 11.0 and breach["outside_m"] > 0.5, s["fence"]
    assert [f for f in s["failures"] if "fence breached" in f] == [
        f"Q1: fence breached at t = {breach['t_s']:.2f} s, {breach['outside_m']:.2f} m outside the fence "
        f"(fence.breach_m 0.5; the companion's action: land)"], s["failures"]
    comp = s["links"]["Q1"]["companion"]
    assert comp["exit_code"] == 1 and comp["fence"]["breach"]["outside_m"] > 0.5, comp["fence"]
    reasons = [e["reason"] for e in comp["events"]]
    assert any(x.startswith("fence breached at t = ") and x.endswith("; land") for x in reasons), reasons
    assert reasons[-1] == "mission complete: landed and disarmed", reasons
    # the companion saw it within a control step of the truth (its own state stream, 100 Hz)
    assert abs(comp["fence"]["breach"]["t_s"] - breach["t_s"]) <= 0.02 + 1e-9
