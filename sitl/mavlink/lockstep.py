"""The lockstep gate: physics waits until every connected companion has answered
the state sample it was sent this tick, with a wall-clock timeout that is counted.

A companion is connected while its heartbeats (MAV_TYPE_ONBOARD_CONTROLLER)
arrive; ground stations never gate the clock. Whoever loses a frame on purpose
(a faulty link) says so with :meth:`LockstepGate.excuse`: no wait for that
vehicle this tick.
"""

from __future__ import annotations

import logging
import time

log = logging.getLogger(__name__)

SILENT_COMPANION_S = 3.0  # a companion silent this long (wall) after a timeout stops gating
_REPORTED_COUNTS = (1, 10, 100, 1000)  # lockstep timeouts logged at these counts only


class LockstepGate:
    def __init__(self, n: int, timeout_s: float, busy_wait_s: float = 0.0):
        self.timeout_s = float(timeout_s)
        self.busy_wait_s = max(0.0, float(busy_wait_s))  # poll this long before select()
        self.answered_ms = [-1] * n  # time_boot_ms of each vehicle's latest setpoint
        self._await_ms: list[int | None] = [None] * n  # the sample sent this tick
        self._excused = [False] * n

    def begin_tick(self) -> None:
        self._await_ms = [None] * len(self._await_ms)
        self._excused = [False] * len(self._excused)

    def sent(self, ep, stamp_ms: int) -> None:
        a = self._await_ms[ep.index]
        self._await_ms[ep.index] = stamp_ms if a is None else max(a, stamp_ms)

    def answered(self, i: int, stamp_ms: int) -> None:
        self.answered_ms[i] = max(self.answered_ms[i], stamp_ms)

    def excuse(self, i: int) -> None:
        """Do not wait for vehicle i this tick (a frame of its link was lost)."""
        self._excused[i] = True

    def _waiting(self, endpoints) -> list:
        return [ep for ep in endpoints
                if ep.companion_seen_wall is not None and self._await_ms[ep.index] is not None
                and self.answered_ms[ep.index] < self._await_ms[ep.index] and not self._excused[ep.index]]

    def wait(self, transport, names, t: float, every=None) -> None:
        """Block until no connected companion owes an answer, or the timeout (counted)."""
        deadline = time.monotonic() + self.timeout_s
        spin_until = time.perf_counter() + self.busy_wait_s
        while True:
            transport.poll()
            waiting = self._waiting(transport.endpoints)
            if not waiting:
                return
            now = time.monotonic()
            if every is not None:
                every()
            if now >= deadline:
                for ep in waiting:
                    ep.counters.lockstep_timeouts += 1
                    if ep.counters.lockstep_timeouts in _REPORTED_COUNTS:
                        log.warning("sitl: vehicle %s: lockstep timeout at t=%.3f s: no answer within "
                                    "%s s wall (count %d)", names[ep.index], t, self.timeout_s,
                                    ep.counters.lockstep_timeouts)
                    if now - (ep.companion_seen_wall or now) > SILENT_COMPANION_S:
                        ep.companion_seen_wall = None  # a silent companion no longer gates the clock
                return
            if time.perf_counter() < spin_until:  # a sleeping process wakes ~50 us late
                continue
            transport.wait_readable(waiting, min(deadline - now, 0.05))
