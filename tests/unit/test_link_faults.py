"""Link faults in one place: the delay line (shared with the UDP proxy) and the SITL's faulty link."""

from types import SimpleNamespace

import numpy as np
from conftest import MISSIONS

from sitl.mavlink.link_faults import RX, TX, DelayLine, FaultyLink, frame_msgid
from sitl.mission import load_mission
from sitl.vehicle.faults import FaultSchedule
from sitl.mavlink.transport import LinkCounters


def test_delay_line_releases_in_time_order_first_in_first_out():
    line = DelayLine()
    for release, item in ((2.0, "c"), (1.0, "a"), (1.0, "b"), (3.0, "d")):
        line.push(release, item)
    assert line.next_release() == 1.0 and len(line) == 4
    assert list(line.due(2.0)) == ["a", "b", "c"] and list(line.due(2.5)) == [] and len(line) == 1


class Schedule:
    def __init__(self, down=False, delay=0.0):
        self.down, self._delay = down, delay

    def link_down(self, t, i, stream=()):
        self.streams = getattr(self, "streams", []) + [stream]
        return self.down

    def delay(self, t, i):
        return self._delay


class Gate:
    def __init__(self):
        self.excused, self.answers = [], []

    def excuse(self, i):
        self.excused.append(i)

    def answered(self, i, stamp):
        self.answers.append((i, stamp))


class Transport:
    def __init__(self, ep):
        self.endpoints, self.sent, self.delivered = [ep], [], []

    def transmit(self, ep, frame, stamp):
        self.sent.append((frame, stamp))

    def accept(self, ep, addr, msgs):
        return list(msgs)

    def deliver(self, ep, msg):
        self.delivered.append(msg)


def _setpoint(stamp):
    return SimpleNamespace(get_type=lambda: "SET_ATTITUDE_TARGET", get_msgId=lambda: 82, time_boot_ms=stamp)


def _link(schedule, clock):
    ep = SimpleNamespace(index=0, counters=LinkCounters())
    gate = Gate()
    return FaultyLink(schedule, 1, lambda: clock[0], lambda: clock[0], gate), Transport(ep), ep, gate


def test_a_lost_frame_is_counted_and_excuses_the_lockstep_wait():
    clock = [1.0]
    link, tr, ep, gate = _link(Schedule(down=True), clock)
    link.send(tr, ep, b"frame", 1000)
    link.receive(tr, ep, None, [_setpoint(990)])
    assert tr.sent == [] and tr.delivered == [] and gate.excused == [0, 0]
    assert ep.counters.tx_lost_fault == 1 and ep.counters.rx_lost_fault == 1
    assert not link.send_now_allowed(ep)


def test_latency_holds_frames_and_a_late_setpoint_counts_as_answered_on_arrival():
    clock = [1.0]
    link, tr, ep, gate = _link(Schedule(delay=0.05), clock)
    sp = _setpoint(990)
    link.send(tr, ep, b"frame", 1000)
    link.receive(tr, ep, None, [sp])
    assert tr.sent == [] and tr.delivered == [] and gate.answers == [(0, 990)]
    clock[0] = 1.06
    link.release(tr)
    assert tr.sent == [(b"frame", 1000)] and tr.delivered == [sp]


def test_each_kind_of_frame_draws_its_losses_from_its_own_generator():
    """A frame of another kind in between (a keep-alive sent on a wall-time event) does not
    change which setpoints are lost: the losses of one kind repeat, whatever else is sent."""
    def lost(extra_every):
        m = load_mission(MISSIONS / "paper_static_obstacle.yaml")
        sched = FaultSchedule(m)
        sched.faults = [(type("F", (), {"type": "packet_loss", "probability": 0.2, "start_s": 0.0,
                                         "end_s": None})(), np.array([0]), None)]
        out = []
        for k in range(500):
            if extra_every and k % extra_every == 0:
                sched.link_down(k * 0.01, 0, (TX, 0))  # a HEARTBEAT
            out.append(sched.link_down(k * 0.01, 0, (RX, 82)))  # SET_ATTITUDE_TARGET
        return out

    alone, interleaved = lost(0), lost(3)
    assert alone == interleaved and 60 < sum(alone) < 140  # 20 % of 500, the same frames
    assert frame_msgid(bytes([0xFD, 9, 0, 0, 0, 1, 1, 82, 0, 0])) == 82
    assert frame_msgid(bytes([0xFE, 9, 0, 1, 1, 0])) == 0 and frame_msgid(b"\x00") == -1
