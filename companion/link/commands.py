"""The MAVLink command protocol for the commands the companion waits on.

A COMMAND_LONG goes out with ``confirmation`` 0; unanswered after
``RETRY_S`` of autopilot time it is sent again with ``confirmation`` + 1
(MAVLink: "incremented on each retransmission"), until its COMMAND_ACK
arrives. Time is the autopilot's (the latest state sample), so retries
repeat in lockstep.
"""

from __future__ import annotations

from dataclasses import dataclass

RETRY_S = 1.0


@dataclass
class _Pending:
    params: tuple
    sent_s: float
    confirmation: int = 0


class CommandProtocol:
    def __init__(self, link):
        self.link = link
        self.pending: dict[int, _Pending] = {}  # MAV_CMD -> what is awaited

    def send(self, command: int, params: tuple, now: float) -> None:
        self.link.command(command, *params)
        self.pending[command] = _Pending(tuple(params), now)

    def retry_due(self, now: float) -> None:
        """Send again, with the next confirmation, every command unanswered for RETRY_S."""
        for command, p in list(self.pending.items()):
            if now - p.sent_s > RETRY_S:
                p.confirmation = min(p.confirmation + 1, 255)
                p.sent_s = now
                self.link.command(command, *p.params, confirmation=p.confirmation)

    def acknowledged(self, command: int) -> bool:
        """An ACK arrived: whether it answers a command we were waiting on."""
        return self.pending.pop(command, None) is not None
