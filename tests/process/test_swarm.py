"""Whole stacks over real sockets: SITL + companion processes + Zenoh."""

import json
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml
from conftest import MISSIONS
from harness import flat, free_port_base, free_tcp_port, mission_port_base, quadswarm, wait_for

from sitl.autopilot.machine import Mode
from sitl.runner.series import read_series
from sitl.testing.handles import as_in_a_terminal

pytestmark = pytest.mark.slow



def positions(csv):
    s = read_series(csv)
    return np.c_[s["p_o_n_m"], s["p_o_e_m"], s["p_o_d_m"]]


@pytest.mark.extended  # MAVLink against in-process, held by test_reconfiguration_over_mavlink_and_zenoh
def test_mavlink_circle_follows_the_inproc_run(tmp_path):
    base = mission_port_base(MISSIONS / "paper_circle.yaml")
    r = quadswarm("run", MISSIONS / "paper_circle.yaml", "--out", tmp_path / "m", "--port-base", base)
    assert r.returncode == 0, r.stderr[-2000:]
    quadswarm("run", MISSIONS / "paper_circle.yaml", "--transport", "inproc", "--out", tmp_path / "i")
    s = json.loads((tmp_path / "m" / "summary.json").read_text())
    assert s["transport"] == "mavlink" and s["clock"] == "lockstep" and s["passed"]
    assert s["links"]["Q1"]["sitl"]["rx_setpoints"] > 11000
    assert s["links"]["Q1"]["companion"]["mavlink"]["rx_bad"] == 0
    a, b = positions(tmp_path / "m" / "Q1.csv"), positions(tmp_path / "i" / "Q1.csv")
    assert len(a) == len(b)
    rms = np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1)))
    assert rms < 0.3, rms
    # the .tlog is pymavlink's format and holds the setpoint stream at the control rate
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tmp_path / "m" / "Q1.tlog"))
    stamps = []
    while (msg := log.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        stamps.append(msg._timestamp)
    assert len(stamps) > 12000
    assert 1 / np.median(np.diff(stamps)) == pytest.approx(100.0, rel=0.01)
    # the figures, as documented
    from sitl.runner.plots import FIGURES
    r = quadswarm("plot", tmp_path / "m")
    assert r.returncode == 0, r.stderr
    for name in FIGURES:
        png = tmp_path / "m" / name
        assert png.stat().st_size > 10000 and png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("name,share_rate_hz", [("paper_static_obstacle.yaml", None),
                                                 ("paper_reconfiguration.yaml", None),
                                                 ("paper_reconfiguration.yaml", 25.0)])
def test_lockstep_runs_repeat_exactly(tmp_path, reconfiguration_12s, name, share_rate_hz):
    """Also with four companions avoiding each other over Zenoh (Q1-Q2 start inside d): those
    12 s runs are the session's (reconfiguration_12s), shared with the K-per-process test."""
    figures = []
    for k in range(2):
        if name == "paper_reconfiguration.yaml":
            r = reconfiguration_12s(share_rate_hz, n=k)
            assert r.returncode == 0, r.stderr[-2000:]
            s = r.summary
        else:
            d = yaml.safe_load((MISSIONS / name).read_text())
            d["duration_s"] = 12.0
            d["success"] = {"goal_tolerance_m": None}
            d.setdefault("zenoh", {})["share_rate_hz"] = share_rate_hz
            mission = tmp_path / "short.yaml"
            mission.write_text(yaml.safe_dump(d))
            r = quadswarm("run", mission, "--out", tmp_path / f"run{k}", "--port-base", mission_port_base(d))
            assert r.returncode == 0, r.stderr[-2000:]
            s = json.loads((tmp_path / f"run{k}" / "summary.json").read_text())
        figures.append(flat({k: s[k] for k in ("vehicles", "pairs", "obstacles")}))
    assert figures[0].keys() == figures[1].keys()
    for key, value in figures[0].items():
        assert value == pytest.approx(figures[1][key], abs=1e-9), key


def test_reconfiguration_over_mavlink_and_zenoh(tmp_path, reconfiguration_inproc):
    d = yaml.safe_load((MISSIONS / "paper_reconfiguration.yaml").read_text())
    # every vehicle is at its goal by 88.3 s (in-process; over MAVLink within the same 0.5 m):
    # 100 s hold the whole reconfiguration, its criteria unchanged, without 50 s of hovering
    d["duration_s"] = 100.0
    mission = tmp_path / "reconfiguration_100s.yaml"
    mission.write_text(yaml.safe_dump(d))
    r = quadswarm("run", mission, "--out", tmp_path / "m", "--port-base", mission_port_base(d), timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    m = json.loads((tmp_path / "m" / "summary.json").read_text())
    # against the session's in-process run of the whole 150 s (Section 6's), whose closest
    # approaches all come within the first 100 s (past 88.3 s every vehicle holds its goal)
    _, inproc, i = reconfiguration_inproc
    assert inproc.sim_time_s == pytest.approx(150.0)
    assert all(pair["time_of_min_s"] < 100.0 for pair in i["pairs"].values()), i["pairs"]
    assert m["passed"] and all(v["reached"] for v in m["vehicles"].values())
    for pair, fig in m["pairs"].items():
        assert abs(fig["min_distance_m"] - i["pairs"][pair]["min_distance_m"]) < 0.5, pair
    for vid, link in m["links"].items():
        assert link["companion"]["peers"]["dropped"] == {} and link["companion"]["peers"]["lockstep_timeouts"] == 0
        assert set(link["companion"]["peers"]["seen"]) == {"Q1", "Q2", "Q3", "Q4"} - {vid}


def test_peer_states_shared_at_a_lower_rate_in_lockstep(tmp_path, reconfiguration_12s):
    """The session's 12 s run with peer states at 25 Hz (shared with the lockstep repeats and the
    K-per-process test) against the same mission in-process."""
    r = reconfiguration_12s(25.0)
    assert r.returncode == 0, r.stderr[-3000:]
    d = yaml.safe_load((r.out / "mission.yaml").read_text())
    assert d["zenoh"]["share_rate_hz"] == 25.0 and d["duration_s"] == 12.0
    mission = tmp_path / "share25.yaml"
    mission.write_text(yaml.safe_dump(d))
    quadswarm("run", mission, "--transport", "inproc", "--out", tmp_path / "i")
    for vid, link in r.summary["links"].items():
        peers = link["companion"]["peers"]
        assert peers["dropped"] == {} and peers["lockstep_timeouts"] == 0
        # 25 Hz of the 12 s mission, plus the seconds of streaming before it
        assert 25 * 12 <= peers["published"] <= 25 * 16, peers["published"]
        a, b = positions(r.out / f"{vid}.csv"), positions(tmp_path / "i" / f"{vid}.csv")
        assert len(a) == len(b)
        assert np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))) < 0.3, vid


@pytest.mark.realtime  # free-running (--speed 2): peer ages are the host's scheduling
def test_free_running_clock_uses_the_freshest_peer_state_and_reports_its_age(tmp_path):
    d = yaml.safe_load((MISSIONS / "paper_reconfiguration.yaml").read_text())
    d["vehicles"] = d["vehicles"][:2]
    d["duration_s"] = 4.0
    d["success"] = {"goal_tolerance_m": None}
    mission = tmp_path / "two.yaml"
    mission.write_text(yaml.safe_dump(d))
    r = quadswarm("run", mission, "--speed", "2", "--out", tmp_path / "m", "--port-base", mission_port_base(mission))
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((tmp_path / "m" / "summary.json").read_text())
    assert s["clock"] == "speed 2"
    for vid, link in s["links"].items():
        peers = link["companion"]["peers"]
        # in flight: typically a control step old, never from the future, never older than
        # the flight (before engaging, a stalled start-up once left a peer 1.29 s old)
        assert 0.0 <= peers["age_p50_s"] <= 0.05 and peers["age_p50_s"] <= peers["age_max_s"] < 4.0, peers
        assert "peer data age: p50" in (tmp_path / "m" / f"companion_{vid}.log").read_text()


# -- a SITL in this process, companions as processes ----------------------------------

def _two_vehicle_mission(tmp_path, swarm="t"):
    d = yaml.safe_load((MISSIONS / "paper_reconfiguration.yaml").read_text())
    d["vehicles"] = d["vehicles"][:2]
    d["swarm"] = swarm
    path = tmp_path / "two.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


class Stack:
    def __init__(self, mission_path, n, speed=2.0, log_dir=None):
        log_dir = log_dir or mission_path.parent  # companion logs and reports
        from sitl.mavlink.server import SitlServer
        from sitl.mission import load_mission
        from sitl.ports import local_port_offset
        self.mission = load_mission(mission_path)
        n_all = len(self.mission.vehicles)  # the SITL serves every vehicle of the mission
        self.base = free_port_base(n_all)
        self.server = SitlServer(self.mission, speed=speed, offboard_port_base=self.base,
                                 local_port_base=self.base + local_port_offset(n_all))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.server.run, kwargs={"stop": self.stop.is_set},
                                       daemon=True)
        self.thread.start()
        self.procs, self.logs = [], []
        for i, v in enumerate(self.mission.vehicles[:n]):
            log = open(log_dir / f"{v.id}.log", "w+")
            cmd = [sys.executable, "-m", "companion", "--mission", str(mission_path), "--vehicle", v.id,
                   "--mavlink", f"udpin:127.0.0.1:{self.base + i}",
                   "--report", str(log_dir / f"{v.id}.json"),
                   "--zenoh-listen", f"tcp/127.0.0.1:{self.base + 20 + i}"]
            if i:
                cmd += ["--zenoh-connect", f"tcp/127.0.0.1:{self.base + 20}"]
            self.procs.append(subprocess.Popen(cmd, stdout=log, stderr=log))
            self.logs.append(log)

    def engaged(self, i):
        ap = self.server.autopilots[i]
        return ap.armed and ap.mode is Mode.OFFBOARD and ap.setpoint is not None and ap.setpoint.thrust > 0

    def log_text(self, i):
        self.logs[i].flush()
        self.logs[i].seek(0)
        return self.logs[i].read()

    def close(self):
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        self.stop.set()
        self.thread.join(timeout=5)
        self.server.close()


def test_killed_companion_triggers_the_offboard_failsafe(tmp_path):
    stack = Stack(MISSIONS / "paper_circle.yaml", 1, speed=2.0, log_dir=tmp_path)
    try:
        wait_for(lambda: stack.engaged(0), 30, "the companion to engage")
        wait_for(lambda: stack.server.t > 8.0, 30, "a few seconds of flight")
        stack.procs[0].send_signal(signal.SIGKILL)
        ap = stack.server.autopilots[0]
        wait_for(lambda: ap.failsafe == "offboard", 10, "the failsafe")
        assert ap.mode is Mode.POSCTL  # PX4 without RC: POSCTL shown, a level descent
        loss = ap._mode_since - ap.setpoint.time
        assert loss == pytest.approx(ap.params.offboard_loss_timeout_s, abs=0.011)
        wait_for(lambda: not ap.armed, 60, "landed and disarmed")
    finally:
        stack.close()


def test_peer_crash_garbage_and_token_loss(tmp_path):
    import zenoh

    from companion.peers.zenoh_link import ZenohSettings, session_config
    path = _two_vehicle_mission(tmp_path)
    stack = Stack(path, 2, speed=2.0)
    try:
        wait_for(lambda: stack.engaged(0) and stack.engaged(1), 60, "both companions to engage")
        cfg = session_config(ZenohSettings(connect=[f"tcp/127.0.0.1:{stack.base + 20}"]))
        session = zenoh.open(cfg)
        try:
            pub = session.declare_publisher("quadswarm/t/vehicles/Q2/state")
            # puts before Q1's subscriber is known to this session go nowhere
            wait_for(lambda: pub.matching_status.matching, 10, "Q1's subscriber to be known")
            rng = np.random.default_rng(0)
            for _ in range(50):
                pub.put(rng.bytes(int(rng.integers(0, 120))))
            # a state claiming another id than its key's, on a key no companion publishes on: the
            # newest (the only) sample of that key, so a coalesced intake decodes it too
            from companion.peers.codec import encode
            spoof = session.declare_publisher("quadswarm/t/vehicles/Q3/state")
            wait_for(lambda: spoof.matching_status.matching, 10, "Q1's subscriber to be known")
            spoof.put(encode("Q9", 1, 0, [0, 0, 0], [0, 0, 0]))
        finally:
            session.close()
        stack.procs[1].send_signal(signal.SIGKILL)
        wait_for(lambda: "peer Q2: token lost" in stack.log_text(0), 15, "Q1 to notice Q2's token")
        assert stack.engaged(0)  # Q1 keeps flying, avoiding Q2's last position
        stack.procs[0].terminate()
        stack.procs[0].wait(timeout=10)
        report = json.loads((tmp_path / "Q1.json").read_text())
        dropped = report["peers"]["dropped"]
        # every sample is counted: decoded and dropped by reason, or (a governor shedding peer
        # intake under load) coalesced into the peer's newest, which is decoded
        overload = report["overload"] or {}
        assert sum(dropped.values()) + overload.get("peer_samples_coalesced", 0) >= 51, (dropped, overload)
        assert dropped.get("id_mismatch") == 1, (dropped, overload)  # the payload claiming Q9
    finally:
        stack.close()


def test_another_swarm_is_not_seen():
    from companion.peers.table import PeerTable
    from companion.peers.zenoh_link import ZenohPeers, ZenohSettings
    base = free_tcp_port()
    a = ZenohPeers("alpha", "A1", ZenohSettings(listen=[f"tcp/127.0.0.1:{base}"]), PeerTable("A1"))
    b = ZenohPeers("beta", "B1", ZenohSettings(connect=[f"tcp/127.0.0.1:{base}"]), PeerTable("B1"))
    c = ZenohPeers("alpha", "A2", ZenohSettings(connect=[f"tcp/127.0.0.1:{base}"]), PeerTable("A2"))
    try:
        def a_missing():  # how many of A1's state and token are still to come (either order)
            a.publish(1000, [1, 2, 3], [0, 0, 0])
            return ("A1" not in c.table.peers) + ("A1" not in c.table.alive)
        assert c.wait(a_missing, 0.0, 10)
        b.wait(lambda: 1, 0.0, 0.5)
        assert not b.table.peers and not b.table.alive
    finally:
        for p in (a, b, c):
            p.close()


def test_sigint_stops_a_mavlink_mission_cleanly(tmp_path):
    import socket

    from sitl.ports import local_port_offset
    base = mission_port_base(MISSIONS / "paper_reconfiguration.yaml")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "run", str(MISSIONS / "paper_reconfiguration.yaml"),
                             "--out", str(out), "--port-base", str(base), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=as_in_a_terminal)
    try:
        csv = out / "Q1.csv"
        wait_for(lambda: csv.exists() and csv.read_text().count("\n") > 60, 90, "logged rows")
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["sim_time_s"] > 0
    left = subprocess.run(["pgrep", "-f", str(out / "mission.yaml")], capture_output=True, text=True)
    assert left.stdout.strip() == "", "companion processes left behind"
    for port in range(base + local_port_offset(4), base + local_port_offset(4) + 4):  # the SITL's ports: free again
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", port))
        sock.close()


def test_signed_mission_flies_with_a_signing_companion(tmp_path):
    (tmp_path / "key.txt").write_text("0123456789abcdef" * 4 + "\n")  # 64 hex digits
    d = yaml.safe_load((MISSIONS / "paper_circle.yaml").read_text())
    d["duration_s"] = 5.0
    d["success"] = {"goal_tolerance_m": None}
    d["sitl"] = {"signing_key_file": "key.txt"}
    path = tmp_path / "signed.yaml"
    path.write_text(yaml.safe_dump(d))
    r = quadswarm("run", path, "--out", tmp_path / "out", "--port-base", mission_port_base(path))
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    link = s["links"]["Q1"]["sitl"]
    assert link["rx_signature_rejected"] == 0 and link["rx_setpoints"] > 500
    assert s["vehicles"]["Q1"]["max_tilt_deg"] < 30


def test_a_crashed_companion_fails_the_run_with_its_name_and_code(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "run", str(MISSIONS / "paper_circle.yaml"),
                             "--out", str(out), "--port-base", str(mission_port_base(MISSIONS / "paper_circle.yaml")),
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        csv = out / "Q1.csv"
        wait_for(lambda: csv.exists() and csv.read_text().count("\n") > 60, 60, "logged rows")
        subprocess.run(["pkill", "-9", "-f", f"companion --mission {out / 'mission.yaml'}"], check=True)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    assert "companion Q1 exited with code -9" in err and "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert not s["passed"] and "companion Q1 exited with code -9" in s["failures"][0]
    # the flight until then is kept: figures, link counters, and every logged row
    assert 0.5 < s["sim_time_s"] < 60 and s["vehicles"]["Q1"]["max_tilt_deg"] >= 0
    assert s["links"]["Q1"]["sitl"]["rx_setpoints"] > 50
    assert read_series(out / "Q1.csv")["t_s"][-1] == pytest.approx(s["sim_time_s"], abs=0.05)


def test_companion_flies_from_attitude_and_position_streams(tmp_path):
    """The ArduPilot state path (no ODOMETRY), against the SITL."""
    from sitl.mavlink.server import SitlServer
    from sitl.mission import load_mission
    base = free_port_base()
    mission = load_mission(MISSIONS / "paper_circle.yaml")
    server = SitlServer(mission, lockstep=True, offboard_port_base=base, local_port_base=base + 40)
    proc = subprocess.Popen([sys.executable, "-m", "companion", "--mission", str(MISSIONS / "paper_circle.yaml"),
                             "--vehicle", "Q1", "--mavlink", f"udpin:127.0.0.1:{base}", "--lockstep",
                             "--state-source", "attitude+position"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: server.endpoints[0].companion_seen_wall is not None, 30, "the companion",
                 poll=lambda: server.serve_until(time.monotonic() + 0.05))
        ap = server.autopilots[0]
        for _ in range(int(20 * 100)):  # 20 s of autopilot time, lockstep
            server.step()
        assert ap.armed and ap.mode is Mode.OFFBOARD
        assert server.x[0, 2] < -10.0  # climbing towards the circle's 25 m
        assert server.counters()["Q1"]["lockstep_timeouts"] == 0
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        server.close()


def _faulted(tmp_path, name, duration, faults, **extra):
    d = yaml.safe_load((MISSIONS / "paper_static_obstacle.yaml").read_text())
    d["duration_s"] = duration
    d["faults"] = faults
    d.update(extra)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


@pytest.mark.parametrize("policy", ["auto", "never"])
def test_link_blackout_triggers_the_failsafe_and_the_policy_decides(tmp_path, policy):
    path = _faulted(tmp_path, policy, 30.0, [{"type": "link_blackout", "start_s": 10.0, "end_s": 11.5}],
                    companion={"reengage": policy})
    r = quadswarm("run", path, "--out", tmp_path / "out", "--port-base", mission_port_base(path))
    assert "Failsafe: offboard signal lost" in r.stderr
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    events = s["links"]["Q1"]["companion"]["events"]  # the companion's phase transitions
    left = [e for e in events if e["from"] == "engaged" and e["reason"].startswith("autopilot left offboard")]
    if policy == "never":
        assert r.returncode == 1 and "companion Q1 exited with code 1" in r.stderr
        assert len(left) == 1 and left[0]["to"] == "done"
    else:
        assert r.returncode == 0, r.stderr[-2000:]
        assert len(left) == 1 and left[0]["to"] == "stream"
        assert [e["to"] for e in events].count("engaged") == 2
        assert s["links"]["Q1"]["sitl"]["tx_lost_fault"] > 100  # 1.5 s of telemetry lost
        assert s["obstacles"]["O1"]["min_distance_m"] >= 9.3


LOSSY_MIN_DISTANCE_M = 9.0  # docs/missions.md: 20 % loss, 9.21-9.41 m in 11 runs (lossless 9.50 m)


def test_twenty_percent_packet_loss_in_lockstep(tmp_path):
    """Which frames are lost still depends on wall timing (a lost state excuses its vehicle from
    the tick's wait; the late answer lands on this tick or the next), so runs differ a little:
    the paper's 9.3 m (lossless: 9.50 m) is missed by some; the claim is 0.5 m of the 10 m sphere."""
    path = _faulted(tmp_path, "loss", 60.0, [{"type": "packet_loss", "probability": 0.2}],
                    success={"goal_tolerance_m": None, "obstacle_min_distance_m": LOSSY_MIN_DISTANCE_M})
    r = quadswarm("run", path, "--out", tmp_path / "out", "--port-base", mission_port_base(path))
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    link = s["links"]["Q1"]["sitl"]
    assert link["lockstep_timeouts"] == 0
    lost = link["rx_lost_fault"] + link["tx_lost_fault"]
    assert 0.15 < lost / (lost + link["rx_messages"] + link["tx_messages"]) < 0.25
    assert s["obstacles"]["O1"]["min_distance_m"] >= LOSSY_MIN_DISTANCE_M


def test_companion_crash_fault_leaves_the_vehicle_to_its_failsafe(tmp_path):
    path = _faulted(tmp_path, "crash", 12.0, [{"type": "companion_crash", "start_s": 5.0}],
                    success={"goal_tolerance_m": None})
    r = quadswarm("run", path, "--out", tmp_path / "out", "--port-base", mission_port_base(path))
    assert r.returncode == 0, r.stderr[-2000:]
    assert "fault: companion Q1 killed at t=5.00 s" in r.stderr
    assert "Failsafe: offboard signal lost" in r.stderr and "Failsafe: landing" in r.stderr
    s = read_series(tmp_path / "out" / "Q1.csv")
    moving = np.linalg.norm(np.c_[s["v_o_n_m_s"], s["v_o_e_m_s"]], axis=1)
    assert moving[s["t_s"] < 5.0].max() > 1.5 and moving[s["t_s"] > 9.0].max() < 0.3  # held


@pytest.mark.extended  # a bad link's rule: test_user_hil_example's bad link and test_companion_link
@pytest.mark.realtime  # the latency is wall time: which frames are lost, and the closest pair, vary
def test_reconfiguration_survives_loss_and_latency(tmp_path):
    """20 % packet loss and 10 +- 5 ms latency on every link: a wired companion's worst day."""
    d = yaml.safe_load((MISSIONS / "paper_reconfiguration.yaml").read_text())
    d["faults"] = [{"type": "packet_loss", "probability": 0.2},
                   {"type": "latency", "mean_s": 0.010, "jitter_s": 0.005}]
    d["controller"]["latency_s"] = 0.02  # the known part of the delay, for the prediction
    # 0.8 d: which frames are lost depends on wall timing, so runs differ; the closest pair after
    # separation was 8.46-9.25 m over five runs (0.85 d missed once, by 0.04 m)
    d["success"].update({"min_pair_distance_m": 8.0, "max_tilt_deg": None})
    # the bad link slows the vehicles down (Q4 took 134-150+ s instead of 88 s; 145.9 s on a
    # loaded host on 22 Dec): give them time
    d["duration_s"] = 240.0
    path = tmp_path / "lossy.yaml"
    path.write_text(yaml.safe_dump(d))
    r = quadswarm("run", path, "--out", tmp_path / "out", "--port-base", mission_port_base(path), timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert all(v["final_error_m"] < 0.2 for v in s["vehicles"].values())
    assert all(p["min_distance_m"] >= 8.0 for k, p in s["pairs"].items() if k != "Q1-Q2")
    assert all(link["sitl"]["lockstep_timeouts"] == 0 for link in s["links"].values())


@pytest.mark.realtime  # free-running (--speed 2): peer ages are the host's scheduling
def test_peers_share_unix_time_across_autopilot_clocks_10_s_apart_drifting_100_ppm(tmp_path):
    """Each SITL autopilot on its own clock (Q2 booted 10 s earlier and 100 ppm fast): peer
    states are stamped in UNIX time from SYSTEM_TIME, so they are never stale."""
    d = yaml.safe_load((MISSIONS / "paper_reconfiguration.yaml").read_text())
    d["vehicles"] = [{"id": "Q1", "start": [0.0, -4.0, 0.0], "goal": [0.0, 4.0, 3.0]},
                     {"id": "Q2", "start": [0.5, 4.0, 0.0], "goal": [0.5, -4.0, 3.0]}]
    d["nsb"]["d_m"] = 2.0
    d["duration_s"] = 12.0
    d["success"] = {"goal_tolerance_m": None}
    d["sitl"] = {"vehicles": {"Q2": {"clock_offset_s": 10.0, "clock_drift_ppm": 100.0}}}
    mission = tmp_path / "clocks.yaml"
    mission.write_text(yaml.safe_dump(d))
    r = quadswarm("run", mission, "--speed", "2", "--out", tmp_path / "m", "--port-base", mission_port_base(mission))
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((tmp_path / "m" / "summary.json").read_text())
    for vid, link in s["links"].items():
        peers = link["companion"]["peers"]
        assert peers["time_base"] == "UNIX time" and peers["clock"]["samples"] >= 5, peers
        # on autopilot time the ages would be 10 s off; in flight, typically a control step
        # old, fresher than stale_after_s (0.5 s) at p99 (a loaded host may stall a step)
        assert 0.0 <= peers["age_p50_s"] <= 0.05 and peers["age_p99_s"] < 0.5, peers
        assert peers["age_max_s"] < 4.0, peers
        log = (tmp_path / "m" / f"companion_{vid}.log").read_text()
        assert "peer time base: UNIX time from SYSTEM_TIME" in log and ": lost" not in log
    a, b = positions(tmp_path / "m" / "Q1.csv"), positions(tmp_path / "m" / "Q2.csv")
    n = min(len(a), len(b))
    # with equal clocks this crossing passes at 1.56 m (0.78 d); a stale or misplaced peer less
    assert np.min(np.linalg.norm(a[:n] - b[:n], axis=1)) >= 0.6 * 2.0
