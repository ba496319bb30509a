"""One companion's wall-clock driver: the autopilot's first heartbeat, the wall-clock events
(a stop request, a silent autopilot, the tick), messages read in batches of which only the
newest state sample is used, and the wait for a parameter's echo at the end. One companion
per process runs :meth:`Driver.run`; :mod:`sitl.hosting.host` calls the same pieces for
several companions in one process."""

from __future__ import annotations

import time

from companion.core import events as ev
from companion.core.phases import Phase

AUTOPILOT_LOSS_S = 3.0
TICK_S = 0.25  # wall: how often deadlines are looked at


def param_name(msg) -> str:
    name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
    return name.rstrip("\x00")


class Driver:
    """Drives a :class:`companion.runtime.process.Companion` by the wall clock."""

    def __init__(self, comp):
        self.comp = comp
        self._found = self._next_tick = 0.0
        self._stop_sent = False
        self._restored = False

    def run(self, stop=None, heartbeat_timeout_s: float = 10.0) -> int:
        comp, link = self.comp, self.comp.link
        self.connected(link.wait_heartbeat(heartbeat_timeout_s, stop))
        while comp.phase is not Phase.DONE:
            if not self.wall_events(stop):
                msgs = link.recv_batch(0.2)
                t0 = time.perf_counter()
                self.on_batch(msgs)
                if comp.governor is not None:  # the loop's busy time
                    comp.governor.meter.add(time.perf_counter() - t0)
        end, msgs = time.monotonic() + 1.0, ()
        while self.restoring(end, msgs):  # wait a moment for the parameter's echo
            msgs = link.recv_batch(0.1)
        return comp.exit_code

    def connected(self, hb) -> None:
        """The autopilot's first heartbeat: the phase machine starts."""
        self._found = time.monotonic()
        self._next_tick = self._found + TICK_S
        self.comp.do(ev.Connected(hb.autopilot, hb.get_srcSystem(), hb.get_srcComponent()))
        self.comp.ready.readiness(hb)

    def wall_events(self, stop=None) -> bool:
        """A wall-clock event that is due (a stop request, a silent autopilot, the tick),
        handled; False if none was."""
        now = time.monotonic()
        if stop is not None and not self._stop_sent and stop():
            self._stop_sent = True
            self.comp.do(ev.Stop())
        elif self.comp.link.autopilot_silent_for() > AUTOPILOT_LOSS_S:
            self.comp.do(ev.AutopilotLost(AUTOPILOT_LOSS_S))
        elif now >= self._next_tick:
            self._next_tick = now + TICK_S
            self.comp.do(ev.Tick(now - self._found))
        else:
            return False
        return True

    def restoring(self, until: float, msgs=()) -> bool:
        """Done, and still waiting (until the monotonic time ``until``) for the echo of
        the thrust parameter it set back (looked for in ``msgs``)."""
        thrust_param = self.comp.profile.thrust_param
        self._restored = self._restored or any(m.get_type() == "PARAM_VALUE" and param_name(m) == thrust_param
                                               for m in msgs)
        return self.comp.restore_sent and not self._restored and time.monotonic() < until

    def on_batch(self, msgs) -> None:
        """Messages read together, in order, but only the newest state sample of each kind:
        a companion that fell behind answers the newest state, never a queue of old ones
        (:mod:`companion.runtime.overload`)."""
        comp = self.comp
        if comp.operator is not None:  # the operator's commands first: never shed, never behind a batch
            comp.operator.poll()
        kind = comp.state_kind
        if sum(m.get_type() == kind for m in msgs) > 1:
            newest = max(i for i, m in enumerate(msgs) if m.get_type() == kind)
            keep = [m for i, m in enumerate(msgs) if m.get_type() != kind or i == newest]
            if comp.governor is not None:
                comp.governor.superseded_samples(len(msgs) - len(keep))
            msgs = keep
        for msg in msgs:
            if comp.phase is Phase.DONE:  # finished mid-batch: the rest is not acted on
                return
            comp.on_message(msg)
