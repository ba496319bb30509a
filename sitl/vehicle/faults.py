"""The mission's ``faults:`` section as functions of mission time. Pure.

Dynamics faults (``wind``, ``gust``, ``rotor_degradation``) and
``telemetry_noise`` act under every transport; link faults
(``link_blackout``, ``packet_loss``, ``latency``), ``companion_crash`` and
``zenoh_partition`` (applied by the companions) need the MAVLink transport,
where a link and companion processes exist.
"""

from __future__ import annotations

import math

import numpy as np

from companion.lib.frames import enu_to_ned, quat_to_rotation, rotation_to_quat, skew
from sitl.vehicle.state import P, Q, V


LOSS_STREAMS = 7  # the packet-loss generators' place in the seed sequence (after the seed itself)


class FaultSchedule:
    def __init__(self, mission):
        self.n = len(mission.vehicles)
        index = {v.id: v.index for v in mission.vehicles}
        to_ned = enu_to_ned if mission.spec.frame == "enu" else (lambda p: np.asarray(p, float))
        self.faults = []
        for f in mission.spec.faults:
            rows = np.array([index[v] for v in f.vehicles] or range(self.n), int)
            force = to_ned(f.force_n) if getattr(f, "force_n", None) is not None else None
            self.faults.append((f, rows, force))
        self.rng = np.random.default_rng(mission.spec.simulation.seed)
        self._seed = mission.spec.simulation.seed
        self._loss: dict = {}  # (vehicle, stream) -> its own generator of packet-loss draws

    @staticmethod
    def _on(f, t: float) -> bool:
        return 0.0 <= t and t >= f.start_s and (f.end_s is None or t < f.end_s)

    def active(self, kind: str, t: float):
        return [(f, rows, force) for f, rows, force in self.faults if f.type == kind and self._on(f, t)]

    def force(self, t: float):
        """External force (N, 3), NED, N, or None."""
        out = None
        for f, rows, force in self.faults:
            if f.type not in ("wind", "gust") or not self._on(f, t):
                continue
            scale = 1.0
            if f.type == "gust":
                scale = 0.5 * (1.0 - math.cos(2 * math.pi * (t - f.start_s) / (f.end_s - f.start_s)))
            out = np.zeros((self.n, 3)) if out is None else out
            out[rows] += scale * force
        return out

    def rotor_efficiency(self, t: float):
        """Thrust fraction of every rotor (N, 4), or None when all are healthy."""
        out = None
        for f, rows, _ in self.active("rotor_degradation", t):
            out = np.ones((self.n, 4)) if out is None else out
            out[rows, f.rotor - 1] *= f.fraction
        return out

    def noisy(self, t: float, x: np.ndarray) -> np.ndarray:
        """State rows as the sensors report them (position, body velocity, attitude)."""
        noise = self.active("telemetry_noise", t)
        if not noise:
            return x
        x = x.copy()
        for f, rows, _ in noise:
            k = len(rows)
            x[rows, P] += self.rng.normal(0.0, f.position_std_m, (k, 3))
            x[rows, V] += self.rng.normal(0.0, f.velocity_std_m_s, (k, 3))
            if f.attitude_std_rad > 0:
                for i, phi in zip(rows, self.rng.normal(0.0, f.attitude_std_rad, (k, 3))):
                    R = quat_to_rotation(x[i, Q]) @ (np.eye(3) + skew(phi) + 0.5 * skew(phi) @ skew(phi))
                    u, _, vt = np.linalg.svd(R)
                    x[i, Q] = rotation_to_quat(u @ vt)
        return x

    def link_down(self, t: float, i: int, stream: tuple = ()) -> bool:
        """Is vehicle i's MAVLink link blacked out, or is this frame lost? ``stream`` names the
        frame's kind (direction, message id): each kind draws its losses from its own generator,
        so a frame sent on a wall-time event (a keep-alive while the clock stalls, a command
        resent) never shifts which frames of another kind are lost, and lockstep runs repeat."""
        for f, rows, _ in self.faults:
            if not self._on(f, t) or i not in rows:
                continue
            if f.type == "link_blackout":
                return True
            if f.type == "packet_loss" and self._loss_rng(i, stream).random() < f.probability:
                return True
        return False

    def _loss_rng(self, i: int, stream: tuple):
        rng = self._loss.get((i, stream))
        if rng is None:
            rng = self._loss[(i, stream)] = np.random.default_rng([self._seed, LOSS_STREAMS, i, *stream])
        return rng

    def delay(self, t: float, i: int) -> float:
        """One-way delay of a frame on vehicle i's link now, s (0 without a latency fault)."""
        out = 0.0
        for f, rows, _ in self.faults:
            if f.type == "latency" and self._on(f, t) and i in rows:
                out += max(0.0, f.mean_s + self.rng.uniform(-f.jitter_s, f.jitter_s))
        return out

    def crashes(self):
        """(mission time, vehicle index) of each companion crash."""
        return sorted((f.start_s, int(r)) for f, rows, _ in self.faults if f.type == "companion_crash"
                      for r in rows)
