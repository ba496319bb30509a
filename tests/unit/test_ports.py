"""The UDP ports of a run over MAVLink: a plan whose ranges collide is refused, naming
the mission field and what it should be (sitl.ports.port_plan_problem)."""

import pytest
from conftest import MISSIONS

from sitl.mission import load_mission
from sitl.ports import gcs_port_base_for, gcs_port_offset, local_port_offset, port_plan_problem

GCS = (18570, 14550)  # PX4 SITL's ground-station links: 18570 + i -> 14550


def test_px4s_ports_give_vehicle_10_every_ground_station_link():
    assert port_plan_problem(10, 14540, 14580, GCS) is None  # PX4's plan holds up to 10 vehicles
    why = port_plan_problem(16, 14540, 14580, GCS)
    assert why.startswith("sitl.gcs_remote_port: 14550 is vehicle 10's companion port")
    assert "sitl.offboard_port_base above 14550 or at most 14534" in why and "sitl.gcs_link: false" in why
    assert port_plan_problem(16, 14540, 14580, None) is None  # no ground-station links: no clash


def test_the_sitls_own_ports_must_not_overlap_the_companions():
    why = port_plan_problem(64, 14540, 14580, None)
    assert why.startswith("sitl.local_port_base: 14580-14643 (the SITL's ports) overlaps the companions' "
                          "ports 14540-14603")
    assert "at least 14604" in why
    assert port_plan_problem(64, 14700, 14580, GCS) is None
    why = port_plan_problem(4, 18568, 14580, GCS)
    assert why.startswith("sitl.gcs_port_base: 18570-18573")


def test_port_base_keeps_the_sitl_past_the_companions_but_not_off_the_ground_station_port():
    for n in (1, 16, 64):
        assert port_plan_problem(n, 20000, 20000 + local_port_offset(n), GCS, True) is None
    why = port_plan_problem(16, 14545, 14545 + 40, GCS, True)
    assert why.startswith("sitl.gcs_remote_port: 14550 is vehicle 5's companion port (--port-base 14545 + 5)")


@pytest.mark.parametrize("name", ["swarm16_crossing.yaml", "swarm16_crossing_share25.yaml",
                                  "swarm16_crossing_velsphere.yaml", "swarm64_ring.yaml",
                                  "paper_reconfiguration.yaml", "paper_circle.yaml"])
def test_every_shipped_swarm_runs_on_its_own_ports(name):
    m = load_mission(MISSIONS / name)
    s = m.spec.sitl
    assert port_plan_problem(len(m.vehicles), s.offboard_port_base, s.local_port_base,
                             (s.gcs_port_base, s.gcs_remote_port) if s.gcs_link else None) is None


def test_port_base_moves_the_ground_station_links_too():
    """Two runs side by side with their own --port-base never share a ground-station port
    (they used to both send from 18570 + i, the second falling back to an ephemeral port)."""
    for n in (1, 4, 16, 64):
        gcs = gcs_port_base_for(30000, n)
        assert gcs == 30000 + gcs_port_offset(n)
        assert port_plan_problem(n, 30000, 30000 + local_port_offset(n), (gcs, 14550), True) is None
        sitl_ports = range(30000 + local_port_offset(n), 30000 + local_port_offset(n) + n)
        assert not set(range(gcs, gcs + n)) & (set(sitl_ports) | set(range(30000, 30000 + n)))
    assert gcs_port_base_for(30000, 4, explicit=18570) == 18570  # --gcs-port-base wins
    assert gcs_port_base_for(None, 4) is None  # no --port-base: the mission's sitl.gcs_port_base


def test_free_port_base_draws_inside_the_range_and_skips_a_taken_ground_station_port(monkeypatch):
    import socket

    import sitl.ports as ports
    monkeypatch.setattr(ports, "PORT_RANGE", (41000, 41200))
    monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        bases = {ports.free_port_base(1) for _ in range(30)}
        assert all(41000 <= b < 41200 - gcs_port_offset(1) - 1 for b in bases)
        blocked = min(bases)
        taken.bind(("127.0.0.1", blocked + gcs_port_offset(1)))
        assert blocked not in {ports.free_port_base(1) for _ in range(60)}
    finally:
        taken.close()


def test_each_pytest_xdist_worker_draws_from_its_own_slice(monkeypatch):
    import sitl.ports as ports
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", "2")
    slices = []
    for worker in ("gw0", "gw1"):
        monkeypatch.setenv("PYTEST_XDIST_WORKER", worker)
        slices.append(ports.worker_port_range())
        assert all(slices[-1][0] <= ports.free_port_base(4) < slices[-1][1] for _ in range(20))
    assert slices == [(20000, 40000), (40000, 60000)]
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "master")  # not a worker: the whole range
    assert ports.worker_port_range() == ports.PORT_RANGE
