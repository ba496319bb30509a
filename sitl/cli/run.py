"""``quadswarm run``: fly a mission (MAVLink processes or in-process) and write its outputs."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from pathlib import Path

from sitl.cli.common import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_PASSED, bad, sigterm_as_interrupt, utc_stamp
from sitl.ports import PortInUseError


def add_parser(sub) -> None:
    run = sub.add_parser(
        "run", help="run a mission and write summary.json, time series and the resolved mission",
        description="Run MISSION and write DIR/summary.json, DIR/<vehicle>.csv (see "
                    "sitl/runner/series.py for the columns) and DIR/mission.yaml (the mission as run, "
                    "every default filled in).",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("mission", type=Path, help="mission YAML file (see mission_configs/)")
    run.add_argument("--transport", choices=["mavlink", "inproc"], default="mavlink",
                     help="mavlink: the SITL autopilots here, one companion process per vehicle over "
                          "MAVLink/UDP on loopback; inproc: dynamics and control coupled in one "
                          "process, torque level (the golden reference); default: %(default)s")
    clock = run.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                       help="mavlink: physics waits for every companion's answer (default): "
                            "as fast as the machine allows, repeatable")
    clock.add_argument("--speed", type=float, default=None, metavar="N",
                       help="mavlink: free-running clock at N times real time instead of lockstep")
    run.add_argument("--port-base", type=int, default=None, metavar="PORT",
                     help="mavlink: companions listen on PORT+i, the SITL sends from PORT+L+i with "
                          "L = max(40, vehicles) and its ground-station links from PORT+2L+i, Zenoh peers "
                          "listen on PORT+20+i (TCP) (default: the mission's sitl and zenoh sections: "
                          "14540 / 14580 / 18570 / 7450)")
    run.add_argument("--companions-per-process", type=int, default=1, metavar="K",
                     help="mavlink: K companions in each companion process, for simulation (one "
                          "Zenoh session per process; each companion keeps its own MAVLink link, "
                          "publisher and liveliness token); default 1: one process per vehicle, "
                          "as deployed")
    run.add_argument("--out", type=Path, default=None, metavar="DIR",
                     help="output directory; default: a new runs/<mission>-<UTC time>/. "
                          "An existing non-empty DIR is refused unless --overwrite")
    run.add_argument("--overwrite", action="store_true", help="allow writing into an existing non-empty DIR")
    run.add_argument("--plot", action="store_true", help="also write the figures (see quadswarm plot)")
    view = run.add_argument_group("Foxglove (pip install -e '.[view]'; see docs/live_view.md)")
    view.add_argument("--live", action="store_true",
                      help="serve the run live to Foxglove (its WebSocket protocol) on 127.0.0.1")
    view.add_argument("--live-port", type=int, default=8765, metavar="PORT", help="--live's port (default 8765)")
    view.add_argument("--live-wait", type=float, default=0.0, metavar="S",
                      help="--live: wait up to S seconds for a client to subscribe before flying (default 0)")
    view.add_argument("--mcap", action="store_true", help="also write the same channels to DIR/run.mcap")
    out = run.add_mutually_exclusive_group()
    out.add_argument("--quiet", action="store_true", help="print nothing but errors")
    out.add_argument("--json", action="store_true", help="print only summary.json to stdout")


def _prepare_out(args, name: str) -> Path:
    out = args.out
    if out is None:
        out = Path("runs") / f"{name}-{utc_stamp()}"
    if out.exists() and not out.is_dir():
        raise SystemExit(bad(f"{out}: --out: exists and is not a directory"))
    if out.is_dir() and any(out.iterdir()) and not args.overwrite:
        raise SystemExit(bad(f"{out}: --out: directory exists and is not empty; "
                              f"choose another or pass --overwrite"))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SystemExit(bad(f"{out}: --out: cannot create: {exc.strerror}")) from None
    return out


def write_json_atomic(path: Path, data) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def main(args) -> int:
    import yaml

    from sitl.mission import MissionError, load_mission

    try:
        mission = load_mission(args.mission)
    except MissionError as exc:
        return bad(str(exc))
    if args.transport == "inproc":  # these need a link and companion processes
        from sitl.mission.simulation import PROCESS_FAULT_TYPES
        for i, f in enumerate(mission.spec.faults):
            if f.type in PROCESS_FAULT_TYPES:
                return bad(f"{args.mission}: faults[{i}].type: {f.type!r} needs --transport mavlink "
                            f"(there is no link or companion process in-process)")
    if args.companions_per_process < 1:
        return bad(f"--companions-per-process: {args.companions_per_process}: expected an integer >= 1")
    out = _prepare_out(args, mission.spec.name)
    (out / "mission.yaml").write_text(
        f"# {args.mission} as run, every default filled in\n"
        + yaml.safe_dump(mission.spec.model_dump(mode="json"), sort_keys=False), encoding="utf-8")

    from sitl.runner.series import SeriesRecorder
    from sitl.runner.summary import summarize

    recorder = SeriesRecorder(out, mission.vehicle_ids, mission.obstacles)
    quiet = args.quiet or args.json
    if not quiet:
        print(f"running {mission.spec.name} ({len(mission.vehicles)} vehicle(s), "
              f"{mission.spec.duration_s:g} s, transport {args.transport}) -> {out}",
              file=sys.stderr)
        if args.transport == "mavlink":
            from sitl.vehicle import kernels
            if kernels.rate_mode_tick_compiled is None:
                print("physics: the numpy path (numba is not installed; pip install -e '.[fast]' "
                      "for the compiled kernel, several times faster)", file=sys.stderr)
    extra = {}
    from sitl.runner.progress import RunProgress
    progress = RunProgress(mission, enabled=not quiet)
    view, recorder, progress = _open_view(args, mission, out, recorder, progress, quiet)
    with sigterm_as_interrupt(), contextlib.closing(progress), contextlib.closing(view or _Nothing()):
        if args.transport == "inproc":
            from sitl.runner.inproc import run_inproc
            result = run_inproc(mission, recorder, progress)
        else:
            from sitl.runner.mavlink_run import PortPlanError, RunError, run_mavlink
            lockstep = args.speed is None
            try:
                result, counters = run_mavlink(mission, out / "mission.yaml", recorder,
                                               lockstep=lockstep, speed=args.speed or 1.0,
                                               port_base=args.port_base, report_dir=out,
                                               progress=progress,
                                               on_server=None if view is None else view.attach_server,
                                               companions_per_process=args.companions_per_process)
            except (RunError, OSError) as exc:  # a port taken is bad input (exit 2), named in one line
                print(f"quadswarm run: {exc}", file=sys.stderr)
                write_json_atomic(out / "summary.json", {"mission": mission.spec.name, "passed": False,
                                                         "transport": args.transport, "failures": [str(exc)]})
                return EXIT_BAD_INPUT if isinstance(exc, (PortInUseError, PortPlanError)) else EXIT_FAILED
            from sitl.vehicle import kernels
            extra = {"clock": "lockstep" if lockstep else f"speed {args.speed:g}", "links": counters,
                     "end_action": getattr(result, "end_action", None),
                     "physics_backend": "numpy" if kernels.rate_mode_tick_compiled is None else "compiled",
                     "companions_per_process": args.companions_per_process,
                     "degradation": degradation(counters)}
    if result.stopped_by is not None:
        print(f"quadswarm run: {result.stopped_by}; the summary covers the flight until then",
              file=sys.stderr)
    summary = summarize(mission, result.series, args.transport, result.wall_time_s, result.interrupted,
                        extra, result.stopped_by)
    write_json_atomic(out / "summary.json", summary)
    if args.json:
        print(json.dumps(summary, indent=2))
    elif not args.quiet:
        _print_summary(summary, out)
    if args.plot:
        from sitl.cli.tools import plot
        plot(out, None, quiet)
    return EXIT_PASSED if summary["passed"] else EXIT_FAILED


class _Nothing:
    def close(self) -> None:
        pass


def _open_view(args, mission, out: Path, recorder, progress, quiet: bool):
    """--live / --mcap: (the view or None, the recorder and progress display that feed it)."""
    if not (args.live or args.mcap):
        return None, recorder, progress
    from sitl.runner.view import RunView, ViewUnavailable
    try:
        view = RunView(mission, out / "run.mcap" if args.mcap else None, args.live_port if args.live else None)
    except ViewUnavailable as exc:
        progress.close()
        recorder.close()
        raise SystemExit(bad(str(exc))) from None
    if args.live and not quiet:
        print(f"live view: ws://127.0.0.1:{view.port} (Foxglove: Open connection, Foxglove WebSocket; "
              f"layout docs/foxglove/quadswarm_layout.json)", file=sys.stderr)
    if args.live and args.live_wait > 0 and not view.wait_for_client(args.live_wait) and not quiet:
        print(f"live view: no client subscribed within {args.live_wait:g} s; flying on", file=sys.stderr)
    return view, view.tee(recorder), view.progress(progress)


def degradation(links: dict) -> dict:
    """What the companions shed under overload (:mod:`companion.runtime.overload`; only those that
    did), and per vehicle the longest gap between setpoints the SITL saw in flight (s) and
    its offboard failsafes."""
    shed = {}
    for vid, link in links.items():
        over = (link.get("companion") or {}).get("overload") or {}
        if over.get("max_level") or over.get("superseded_samples"):
            shed[vid] = {k: over.get(k) for k in ("max_level", "changes", "seconds_at_level", "superseded_samples",
                                                  "control_steps_held", "shares_skipped", "peer_samples_coalesced")}
    sitl = {vid: link.get("sitl", {}) for vid, link in links.items()}
    return {"companions": shed, "max_setpoint_gap_s": {v: c.get("max_setpoint_gap_s") for v, c in sitl.items()},
            "failsafes": {v: c.get("failsafes") for v, c in sitl.items()}}


def _print_summary(s: dict, out: Path) -> None:
    w = sys.stderr
    print(f"{s['mission']}: {'PASSED' if s['passed'] else 'FAILED'}  sim {s['sim_time_s']:.1f} s in "
          f"{s['wall_time_s']:.2f} s wall ({s['real_time_factor']:.1f}x real time)", file=w)
    def f(x, fmt):  # a figure that may be missing (e.g. no thrust in flight: it never left the ground)
        return "-" if x is None else format(x, fmt)
    for vid, v in s["vehicles"].items():
        ttg = "-" if v["time_to_goal_s"] is None else f"{v['time_to_goal_s']:.1f} s"
        print(f"  {vid}: final error {f(v['final_error_m'], '.3f')} m, goal at {ttg}, max tilt "
              f"{f(v['max_tilt_deg'], '.1f')} deg, thrust {f(v['min_thrust_n'], '.2f')}.."
              f"{f(v['max_thrust_n'], '.2f')} N", file=w)
    if s["pairs"]:
        ranked = sorted(s["pairs"].items(), key=lambda kv: kv[1]["min_distance_m"])
        for name, p in ranked[:2]:
            print(f"  pair {name}: min distance {p['min_distance_m']:.2f} m "
                  f"(started {p['initial_distance_m']:.2f} m)", file=w)
    for oid, o in s["obstacles"].items():
        print(f"  obstacle {oid}: min distance {o['min_distance_m']:.2f} m", file=w)
    for f in s["failures"]:
        print(f"  FAIL {f}", file=w)
    print(f"  wrote {out}/summary.json", file=w)


