"""A swarm across hosts with real network hops (network namespaces and veth links):
host A runs a SITL for Q1-Q2 and their companions, host B one for Q3-Q4 and theirs,
host R a Zenoh router; A and B reach each other only through R. The mission
(mission_configs/hosts_reconfiguration.yaml, d = 4 m, 30 s) flies in real time.

Figures are printed (run with -s to see them): peer-state ages per vehicle, when each
engaged, each pair's closest distance, the outage's closest pair and when sharing
resumed, the operator's hold from host R (who confirmed, when each was in Hold).
"""

import json
import os
import re
import time

import numpy as np
import pytest
import yaml
from conftest import MISSIONS
from ground_station import GroundStation
from hosts_swarm import ROUTER_PORT, HostsSwarm, pair_minima, wait_for

from sitl.autopilot.types import Mode

MISSION = MISSIONS / "hosts_reconfiguration.yaml"
PLACEMENT = {"A": ["Q1", "Q2"], "B": ["Q3", "Q4"]}
START_S = 60.0  # wall: SITLs and companions up, ready, every peer heard, armed, engaged
FLIGHT_S = 30.0 + 40.0  # the mission, then its end action (hold) and the exit, with margin


@pytest.fixture
def swarm(network, tmp_path):
    swarms = []

    def make(**kw) -> HostsSwarm:
        for name in ("R", *PLACEMENT):
            network.add_host(name)
        s = HostsSwarm(network, tmp_path, kw.pop("mission", MISSION), PLACEMENT, **kw)
        swarms.append(s)
        return s

    load = os.getloadavg()[0]
    yield make
    for s in swarms:
        s.close()
    # real time on a shared machine: the figures above depend on what else runs
    print(f"load average (1 min) at the start {load:.2f}, at the end {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} CPUs")


def _engaged(s: HostsSwarm) -> float:
    """Wait until every companion has engaged; the wall time the last one did."""
    found = wait_for(lambda: all(s.watch.find(v, r"engaged$") for v in s.companions) or
                     any(c.proc.poll() is not None for c in s.companions.values()), START_S,
                     "every companion to engage")
    assert found is True and all(c.proc.poll() is None for c in s.companions.values()), s.logs()
    return max(s.watch.find(v, r"engaged$")[0] for v in s.companions)


def _wait_flown(s: HostsSwarm) -> dict:
    """The companions' exit codes once all have exited; prints the CPU the SITLs and router
    used (the companions' is gone with them: measured just before they end)."""
    wait_for(lambda: any(c.proc.poll() is not None for c in s.companions.values()) or
             s.watch.find(next(iter(s.companions)), "mission time up"), FLIGHT_S, "the mission's end")
    cpu = s.cpu_seconds()
    codes = s.wait_companions(FLIGHT_S)
    print("CPU seconds used by the swarm's processes:", {k: round(v, 1) for k, v in cpu.items()})
    return codes


def _check_flight(s: HostsSwarm, codes: dict) -> dict:
    """All reached their goals (their own verdict, and the simulator's truth at the end);
    every pair at least 0.85 d after it first stood d apart. The pair minima."""
    m = s.mission
    d = m.spec.nsb.d_m
    assert codes == {v: 0 for v in s.companions}, (codes, s.logs())
    t, p = s.truth()
    for v in m.vehicles:
        err = float(np.linalg.norm(p[v.id][-1] - v.goal))
        assert err <= m.spec.success.goal_tolerance_m, (v.id, err)
    minima = pair_minima(t, p, d)
    print("closest pairs after separation:", {k: f"{x:.2f} m" for k, (x, _) in minima.items()})
    for pair, (dist, _) in minima.items():
        assert dist >= 0.85 * d, (pair, dist)
    return minima


def _ages(s: HostsSwarm) -> dict:
    out = {}
    for vid in s.companions:
        peers = s.report(vid)["peers"]
        assert set(peers["seen"]) == set(s.mission.vehicle_ids) - {vid}, (vid, peers["seen"])
        assert peers["time_base"] == "UNIX time", (vid, peers["time_base"])  # clocks 10 s apart on B
        out[vid] = (peers["age_p50_s"], peers["age_p99_s"], peers["age_max_s"])
        print(f"{vid}: peer-state age p50 / p99 / max {' / '.join(f'{x * 1e3:.1f}' for x in out[vid])} ms; "
              f"own clock drift fitted {peers['clock']['drift_ppm']:+.0f} ppm")
    return out


def _engage_spread(s: HostsSwarm) -> float:
    """Prints when each companion engaged and its mission time was up, from the first engaged
    (wall s); the spread of the engagements. The start barrier releases them together: each
    mission clock starts at its own engagement, so a companion engaged late flies on after its
    peers have finished and left, on their ageing states (the peer ages' p99 was 0.6 s so)."""
    t0 = min(s.watch.find(v, r"engaged$")[0] for v in s.companions)
    times = {}
    for v in s.companions:
        ready, engaged, up = (s.watch.find(v, p) for p in (r": ready$", r"engaged$", "mission time up"))
        times[v] = engaged[0] - t0
        print(f"{v}: ready {ready[0] - t0:+.2f} s, engaged {engaged[0] - t0:+.2f} s"
              + (f", mission time up {up[0] - t0:+.2f} s" if up else ""))
    return max(times.values())


def test_a_swarm_across_hosts_flies_through_a_router(swarm):
    s = swarm()
    s.start_router()
    s.start_vehicles()
    _engaged(s)
    _check_flight(s, _wait_flown(s))
    spread = _engage_spread(s)
    assert spread <= 0.25, spread  # together: a settle period (1 s) apart before
    for vid, (p50, p99, _) in _ages(s).items():
        # two hops of a veth and a router: milliseconds, never from the future
        assert 0.0 <= p50 <= 0.05 and p99 < 0.25, (vid, p50, p99)


def test_the_router_killed_for_two_seconds_mid_flight(swarm):
    s = swarm()
    s.start_router()
    s.start_vehicles()
    engaged = _engaged(s)
    # mid-flight: Q1-Q3 and Q2-Q3 come closest about 9 s in
    wait_for(lambda: time.time() >= engaged + 7.0, 10, "7 s of flight")
    killed = s.kill_router()
    wait_for(lambda: time.time() >= killed + 2.0, 5, "2 s without the router")
    listening = s.start_router()
    back = s.router_started  # the router's return: its process started again
    _check_flight(s, _wait_flown(s))
    d = s.mission.spec.nsb.d_m
    t, p = s.truth()
    during = pair_minima(t, p, d, window=(killed, back + 2.0))
    closest = min(during.items(), key=lambda kv: kv[1][0])
    print(f"router down {back - killed:.2f} s (killed to started again; listening {listening - back:.2f} s "
          f"later); closest pair from the kill to 2 s after its return: {closest[0]} {closest[1][0]:.2f} m")
    assert closest[1][0] >= 0.6 * d, closest
    resumed = {}
    for vid in s.companions:
        for peer in set(s.mission.vehicle_ids) - {vid}:
            stale = s.watch.find(vid, rf"peer {peer}: stale", after=killed)
            assert stale is not None, (vid, peer, s.watch.text(vid))
            after = s.watch.find(vid, rf"peer {peer}: (lost|fresh)", after=stale[0])
            assert after is not None, (vid, peer, s.watch.text(vid))
            fresh = s.watch.find(vid, rf"peer {peer}: fresh", after=stale[0])
            assert fresh is not None, (vid, peer, s.watch.text(vid))
            resumed[f"{vid}<-{peer}"] = fresh[0] - back
    print("peers fresh again after the router was started again (s):",
          json.dumps({k: round(v, 3) for k, v in sorted(resumed.items())}))
    assert max(resumed.values()) <= 2.0, resumed
    _ages(s)


def test_a_host_with_a_wrong_zenoh_password_refuses_to_take_off(swarm, tmp_path):
    """Zenoh user/password on the router (its dictionary) and on each host's companions;
    host B's password is wrong: its companions hear nobody, and with the start barrier
    (companion.peer_wait_s) every companion stays on the ground, saying why in one line."""
    (tmp_path / "credentials.txt").write_text("host-a:secret-a\nhost-b:secret-b\n")
    router_cfg = tmp_path / "router.json5"
    router_cfg.write_text(json.dumps({"transport": {"auth": {"usrpwd": {
        "dictionary_file": str(tmp_path / "credentials.txt")}}}}))
    host_cfg = {}
    for host, password in (("A", "secret-a"), ("B", "not-the-password")):
        host_cfg[host] = tmp_path / f"zenoh_{host}.json5"
        host_cfg[host].write_text(json.dumps({"transport": {"auth": {"usrpwd": {
            "user": f"host-{host.lower()}", "password": password}}}}))
    data = yaml.safe_load(MISSION.read_text())
    data.setdefault("companion", {})["peer_wait_s"] = 8.0
    mission = tmp_path / "hosts_auth.yaml"
    mission.write_text(yaml.safe_dump(data))
    s = swarm(mission=mission, zenoh_config=host_cfg, router_config=router_cfg)
    s.start_router()
    s.start_vehicles()
    codes = s.wait_companions(60)
    assert codes == {v: 1 for v in s.companions}, (codes, s.logs())
    t, p = s.truth()
    for vid, host in (("Q1", "A"), ("Q2", "A"), ("Q3", "B"), ("Q4", "B")):
        log = s.watch.text(vid)
        refusals = [line for line in log.splitlines() if "refusing to take off" in line]
        assert len(refusals) == 1, (vid, log)
        named = set(re.search(r"peers (.*?) not heard", refusals[0]).group(1).split(", "))
        # B's hear nobody; A's miss B's (and a neighbour that gave up a moment before)
        expected = set(s.mission.vehicle_ids) - {vid} if host == "B" else {"Q3", "Q4"}
        assert named == expected if host == "B" else named >= expected, refusals[0]
        print(refusals[0])
        seen = set(s.report(vid)["peers"]["seen"])
        assert seen == ({"Q1", "Q2"} - {vid} if host == "A" else set()), (vid, seen)
        if host == "B":
            assert "would take this companion" in log, log
        assert float(np.min(p[vid][:, 2])) > -0.2, (vid, "left the ground")  # p_o rests 0.1 m up


def test_a_hold_from_the_router_host_reaches_every_vehicle_mid_flight(swarm):
    """The operator on host R (the router's, as a ground station beside it): ``quadswarm swarm
    hold`` through the router, started 8 s into the flight; each of the four companions on hosts A
    and B confirms, its autopilot goes to Hold (its own heartbeats, heard by a ground station
    on each host) and stands still (the SITL's truth), and the companion exits 1 saying why."""
    s = swarm()
    s.start_router()
    gcs = GroundStation(s.net, PLACEMENT)  # before the SITLs: every heartbeat they send
    try:
        s.start_vehicles()
        engaged = _engaged(s)
        wait_for(lambda: time.time() >= engaged + 8.0, 10, "8 s of flight")
        router = s.net.hosts["R"].addresses["A"]
        sent = time.time()
        r = s.run_on("R", ["swarm", "hold", s.mission_path, "--zenoh-mode", "client", "--zenoh-connect",
                           f"tcp/{router}:{ROUTER_PORT}", "--sender", "operator-on-R", "--deadline", "5"], 60)
        answered = time.time()
        print(r.stdout.rstrip())
        assert r.returncode == 0, (r.returncode, r.stdout, r.stderr, s.logs())
        assert "from operator-on-R: 4 of 4 confirmed within 5 s" in r.stdout, r.stdout
        rows = {ln.split()[0]: ln for ln in r.stdout.splitlines() if ln.split() and ln.split()[0] in s.companions}
        reason = "operator operator-on-R: hold accepted"
        for vid in s.companions:
            assert rows[vid].split()[1] == "done" and rows[vid].endswith(reason), rows
        codes = s.wait_companions(20)
        assert codes == {v: 1 for v in s.companions}, (codes, s.logs())
        for vid in s.companions:
            assert s.report(vid)["events"][-1]["reason"] == reason, s.report(vid)["events"][-3:]
            assert reason in s.watch.text(vid), s.watch.text(vid)
        heard = {v: s.watch.find(v, r"operator operator-on-R: hold$")[0] for v in s.companions}
        systems = {vid: s.system_of(vid) for vid in s.companions}

        def held(vid):  # the first heartbeat in Hold, armed, after the command was heard
            return next((hb for hb in gcs.modes(*systems[vid], after=heard[vid])
                         if hb[1] == Mode.HOLD.custom_mode and hb[2]), None)
        wait_for(lambda: all(held(v) for v in s.companions), 5, "every autopilot's heartbeat in Hold")
        in_hold = {v: held(v)[0] for v in s.companions}
        until = max(max(in_hold.values()) + 2.0, min(heard.values()) + 6.0)
        wait_for(lambda: time.time() >= until, 10, "6 s after the hold")
        for vid in s.companions:  # and still in Hold, armed: nobody took it elsewhere
            hb = gcs.modes(*systems[vid], after=in_hold[vid])[-1]
            assert hb[1] == Mode.HOLD.custom_mode and hb[2], (vid, hb)
    finally:
        gcs.close()
    s.stop_sitls()
    t, p = s.truth()
    first = min(heard.values())
    still = t >= first + 2.5
    before = (t >= first - 1.0) & (t <= first)
    assert still.sum() >= 100, (t[-1] - first)  # 2 s of truth in Hold at 50 Hz at least (3.5 s waited)
    moved, speed = {}, {}
    for vid in s.companions:
        moved[vid] = float(np.linalg.norm(p[vid][still] - p[vid][still][0], axis=1).max())
        speed[vid] = float(np.linalg.norm(p[vid][before][-1] - p[vid][before][0]) / (t[before][-1] - t[before][0]))
    print(f"hold from host R: the CLI started at flight +{sent - engaged:.1f} s, answered {answered - sent:.2f} s "
          f"later (its start-up, Zenoh session and discovery included); heard by the companions at flight "
          + ", ".join(f"{v} +{heard[v] - engaged:.2f} s" for v in s.companions)
          + "; first Hold heartbeat (1 Hz) after: "
          + ", ".join(f"{v} {in_hold[v] - heard[v]:.2f} s" for v in s.companions))
    print("speed in the second before (m/s):", {v: round(x, 2) for v, x in speed.items()},
          "; moved in Hold from 2.5 s after (m):", {v: round(x, 3) for v, x in moved.items()})
    for vid in s.companions:
        assert moved[vid] <= 0.3, (vid, moved[vid])
