"""One vehicle's companion, wired: the MAVLink link (and its signing), the peers over
Zenoh, the :class:`companion.runtime.process.Companion`, and its report on exit."""

from __future__ import annotations

import gc
import json
import logging
import os

from companion.core.phases import EXIT_BAD_INPUT, EXIT_LINK
from companion.lib.mavlink.signing import SigningKeyError, enable_signing, load_key
from companion.link.bandwidth import LinkTooSlow
from companion.link.mavlink import LinkError, MavlinkLink
from companion.peers.lockstep import PeerExchange
from companion.peers.table import PeerTable
from companion.peers.zenoh_link import ZenohPeers
from companion.runtime.loop import Driver
from companion.runtime.operator import operator_watch
from companion.runtime.options import CompanionOptions
from companion.runtime.overload import Governor, LoadMeter
from companion.runtime.process import Companion
from companion.runtime.view_log import ViewUnavailable, open_view_log

log = logging.getLogger("companion.runtime.process")
MESH_WAIT_S = 10.0  # lockstep: the longest wait for the peers' Zenoh sessions before the autopilot


def run_companion(mission, opts: CompanionOptions, zenoh_settings=None, stop=None) -> int:
    """Fly ``opts.vehicle_id`` of the mission; the exit code."""
    def source(table):
        return ZenohPeers(mission.flight.swarm, opts.vehicle_id, zenoh_settings, table)
    comp = build_companion(mission, opts, source if zenoh_settings is not None else None,
                           None if opts.lockstep else LoadMeter(),
                           zenoh_config=None if zenoh_settings is None else zenoh_settings.config_file)
    if isinstance(comp, int):
        return comp
    if opts.lockstep and opts.peer_wait and comp.peers is not None:
        # the SITL's clock starts once every companion has spoken: only once the mesh is up, or
        # a first step's wait for a peer still connecting times out (and moves the flight)
        absent = comp.peers.await_alive(MESH_WAIT_S)
        if absent:
            log.warning("lockstep: peers %s not on Zenoh after %g s; connecting to the autopilot anyway",
                        ", ".join(absent), MESH_WAIT_S)
    view = None
    gc.freeze()  # start-up objects (schema, dialects) leave the collector: shorter pauses in the loop
    try:
        view = open_view_log(comp, mission, opts.mcap_path)  # --mcap: its own view of the swarm
        return Driver(comp).run(stop=stop, heartbeat_timeout_s=opts.heartbeat_timeout_s)
    except LinkError as exc:
        log.error("%s on %s; is the autopilot running and sending to this endpoint?", exc, opts.link.connection)
        return EXIT_LINK
    except ViewUnavailable as exc:
        log.error("%s", exc)
        return EXIT_BAD_INPUT
    finally:
        if view is not None:
            view.close()
        close_companion(comp, opts.report_path)


def build_companion(mission, opts: CompanionOptions, peer_source=None, meter=None, wrap_source=None,
                    zenoh_config: str | None = None):
    """The link (signed where asked), the peers over ``peer_source(table)`` (None: no peers;
    ``wrap_source(source)``: a wrapper around it, e.g. a simulated partition) and the
    Companion, with an overload governor on ``meter`` (None: never degrade, as in lockstep)
    and the operator's channel on the peers' session (authenticated where ``zenoh_config``,
    else the mission's, has a user/password dictionary); or the exit code of what failed, logged."""
    vehicle = mission.vehicle(opts.vehicle_id)
    lo = opts.link
    try:
        link = MavlinkLink(lo.connection, baud=lo.baud, system_id=vehicle.index + 1,
                           busy_wait_s=lo.busy_wait_s, target_system=lo.target_system)
    except LinkError as exc:
        log.error("%s", exc)
        return EXIT_LINK
    if lo.signing_key_file is not None:
        try:
            enable_signing(link.conn.mav, load_key(lo.signing_key_file), link_id=vehicle.index)
        except SigningKeyError as exc:
            log.error("%s", exc)
            link.close()
            return EXIT_BAD_INPUT
    peers = None
    if peer_source is not None and len(mission.vehicles) > 1:
        try:
            peers = _peer_exchange(mission, opts, peer_source, wrap_source)
        except Exception as exc:  # noqa: BLE001 - zenoh reports config/bind errors as exceptions
            log.error("cannot open the Zenoh session: %s", exc)
            link.close()
            return EXIT_LINK
    governor = None if meter is None else Governor(meter)
    try:
        comp = Companion(mission, opts.vehicle_id, link, opts.autopilot, set_thrust_option=opts.set_thrust_option,
                         peers=peers, state_source=opts.state_source, governor=governor,
                         check_timeout_s=opts.check_timeout_s)
    except LinkTooSlow as exc:  # a serial link too slow for the streams (companion.link.bandwidth): one line
        log.error("%s", exc)
        if peers is not None:
            peers.close()
        link.close()
        return EXIT_BAD_INPUT
    if peers is not None:
        peers.governor = governor
        try:
            config = zenoh_config or mission.flight.zenoh.config_file
            comp.operator = operator_watch(comp, mission, peers.source, config)
        except OSError as exc:
            log.error("the Zenoh config's user/password dictionary: %s", exc)
            close_companion(comp, None)
            return EXIT_BAD_INPUT
    return comp


def close_companion(comp, report_path, companions_in_process: int = 1) -> None:
    """Close its operator channel, peers and link, and write its report (atomically) if asked."""
    if comp.operator is not None:  # before the session it is declared on
        comp.operator.close()
    if comp.peers is not None:
        comp.peers.log_summary()
        comp.peers.close()
    comp.link.close()
    if report_path is not None:
        tmp = f"{report_path}.tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(comp.report(companions_in_process), f, indent=2)
        os.replace(tmp, report_path)


def _peer_exchange(mission, opts: CompanionOptions, peer_source, wrap_source):
    f = mission.flight
    z = f.zenoh
    source = peer_source(PeerTable(opts.vehicle_id, z.stale_after_s, z.peer_timeout_s))
    if wrap_source is not None:
        source = wrap_source(source)
    return PeerExchange(source, set(mission.vehicle_ids) - {opts.vehicle_id}, f.controller.delta_m,
                        f.control_rate_hz, z.share_rate_hz, opts.lockstep, opts.peer_wait, z.lockstep_timeout_s)
