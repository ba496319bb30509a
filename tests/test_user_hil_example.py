"""An example of a user's own hardware-in-the-loop-style test, with the fixtures
that installing quadswarm registers (sitl, companion, swarm, wait_for).

Against the bundled SITL:      pytest tests/test_user_hil_example.py
Against a real autopilot:      pytest tests/test_user_hil_example.py --autopilot-endpoint udpin:0.0.0.0:14540
(the SITL-only test is skipped then; the companion test flies the real vehicle: props off!)
"""

import pytest

from sitl.vehicle.state import V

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
    assert abs(sim.server.x[0, V]).max() < 3.0
    assert "engaging" in comp.log()


def test_my_whole_mission_passes(swarm):
    summary = swarm(HOVER)
    assert summary["_exit_code"] == 0, summary["failures"]
    assert summary["vehicles"]["Q1"]["final_error_m"] < 0.2


def test_my_companion_rides_out_a_bad_link(sitl, companion, mavlink_link, wait_for):
    """20 % loss, 10 +- 5 ms delay, 5 % duplicates on the link, then a 1.5 s blackout."""
    from sitl.testing.link_proxy import Impairment
    from sitl.testing.pytest_plugin import free_port_base
    companion_port = free_port_base()
    proxy, proxy_port = mavlink_link(companion_port, Impairment(drop=0.2, delay_s=0.01, jitter_s=0.005,
                                                                duplicate=0.05))
    sim = sitl(HOVER, speed=1.0, send_to_port=proxy_port)
    companion(HOVER, "Q1", f"udpin:127.0.0.1:{companion_port}")
    ap = sim.autopilot("Q1")
    wait_for(lambda: ap.armed and ap.mode.name == "OFFBOARD", 30, "offboard and armed")
    wait_for(lambda: sim.server.x[0, 2] < -2.5, 30, "the climb")
    assert proxy.counters.dropped > 10 and proxy.counters.duplicated > 0
    proxy.blackout(1.5)  # longer than COM_OF_LOSS_T = 1.0 s: the autopilot fails safe
    wait_for(lambda: ap.failsafe == "offboard", 5, "the offboard-loss failsafe")
    assert ap.mode.name in ("POSCTL", "HOLD", "LAND")  # PX4 without RC: POSCTL, descending


def test_companion_keeps_flying_through_garbage_on_its_port(sitl, companion, wait_for):
    """Random and mutated MAVLink frames sent to the companion's own port."""
    import socket

    import numpy as np

    from companion.link.mavlink_codec import mavlink
    sim = sitl(HOVER, speed=2.0)
    comp = companion(HOVER, "Q1", sim.endpoint("Q1"), "--report", str(sim.mission_path.parent / "r.json"))
    ap = sim.autopilot("Q1")
    wait_for(lambda: ap.armed and ap.mode.name == "OFFBOARD", 30, "offboard and armed")
    port = int(sim.endpoint("Q1").rsplit(":", 1)[1])
    rng = np.random.default_rng(7)
    valid = mavlink.MAVLink_heartbeat_message(2, 12, 0x81, 6 << 16, 4, 3).pack(mavlink.MAVLink(None, 1, 1))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for k in range(300):
        if k % 2:
            data = rng.bytes(int(rng.integers(1, 280)))
        else:
            b = bytearray(valid)
            b[int(rng.integers(0, len(b)))] ^= 0xFF
            data = bytes(b)
        s.sendto(data, ("127.0.0.1", port))
    s.settimeout(0.5)  # the companion answers its autopilot only, never the sender of garbage
    with pytest.raises(socket.timeout):
        s.recvfrom(65535)
    s.close()
    before = ap.setpoint.time
    wait_for(lambda: ap.setpoint.time > before + 2.0, 20, "two more seconds of setpoints")
    assert comp.proc.poll() is None and ap.mode.name == "OFFBOARD"
    import json
    comp.stop()
    report = json.loads((sim.mission_path.parent / "r.json").read_text())
    assert report["mavlink"]["rx_bad"] > 50


TRIO = {
    "name": "my_partition_test",
    "frame": "ned",
    "swarm": "partition_example",
    "vehicles": [{"id": f"Q{i + 1}", "start": [30.0 * i, 0.0, 0.0], "goal": [30.0 * i, 3.0, -4.0]}
                 for i in range(3)],
    "nsb": {"mode": "saturated", "d_m": 5.0},
    "zenoh": {"stale_after_s": 0.5, "peer_timeout_s": 2.0},
    "simulation": {"duration_s": 25.0},
    "success": {"goal_tolerance_m": 0.3},
}


def test_my_swarm_rides_out_a_zenoh_partition(swarm, zenoh_partition):
    """Q2 is cut off from 3 s to 8 s: its peers see it go stale, then lost, then fresh
    again (and it sees the same of them); the mission still passes."""
    summary = swarm(zenoh_partition(TRIO, "Q2", 3.0, 8.0))
    assert summary["_exit_code"] == 0, summary["failures"]
    logs = {vid: open(f"{summary['_out']}/companion_{vid}.log").read() for vid in ("Q1", "Q2", "Q3")}
    for other in ("Q1", "Q3"):  # as the peer policy documents: stale, then lost, then back
        log = logs[other]
        i, j, k = log.find("peer Q2: stale"), log.find("peer Q2: lost"), log.find("peer Q2: fresh")
        assert 0 <= i < j < k, log[-1500:]
        assert "peer Q1: lost" not in log and "peer Q3: lost" not in log
    assert "zenoh partition begins at mission t=3.00 s" in logs["Q2"]
    assert "zenoh partition ends at mission t=8.00 s" in logs["Q2"]
    assert "peer Q1: lost" in logs["Q2"] and "peer Q3: lost" in logs["Q2"]
    dropped = summary["links"]["Q2"]["companion"]["peers"]["dropped"]
    assert dropped.get("partition", 0) > 0  # what it was not allowed to hear, counted
    assert "partition" not in summary["links"]["Q1"]["companion"]["peers"]["dropped"]
