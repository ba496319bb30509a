"""The ``quadswarm`` command line.

Exit codes: 0 the mission's success criteria hold, 1 they do not (or the
run was interrupted), 2 bad input (a one-line message, never a traceback).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import os
import signal
import sys
from pathlib import Path

EXIT_PASSED, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2

_EPILOG = """\
examples:
  quadswarm validate mission_configs/*.yaml
  quadswarm run mission_configs/paper_reconfiguration.yaml --transport inproc --out runs/reconf
  quadswarm run mission_configs/paper_circle.yaml --json

exit codes: 0 success criteria met, 1 not met or interrupted, 2 bad input.
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and exit 2, like every other bad input
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="quadswarm", description=(
                "Fly quadrotor swarms with the saturated displaced-point controller "
                "and NSB collision avoidance, in a bundled SITL or on a real autopilot."),
                epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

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
                          "L = max(40, vehicles), Zenoh peers listen on PORT+20+i (TCP) (default: "
                          "the mission's sitl and zenoh sections: 14540 / 14580 / 7450)")
    run.add_argument("--out", type=Path, default=None, metavar="DIR",
                     help="output directory; default: a new runs/<mission>-<UTC time>/. "
                          "An existing non-empty DIR is refused unless --overwrite")
    run.add_argument("--overwrite", action="store_true", help="allow writing into an existing non-empty DIR")
    run.add_argument("--plot", action="store_true", help="also write the figures (see quadswarm plot)")
    out = run.add_mutually_exclusive_group()
    out.add_argument("--quiet", action="store_true", help="print nothing but errors")
    out.add_argument("--json", action="store_true", help="print only summary.json to stdout")

    sitl = sub.add_parser(
        "sitl", help="run only the SITL autopilots, for your own companion or a ground station",
        description="Serve one PX4-like MAVLink endpoint per mission vehicle (system id i+1, "
                    "component 1), sending from UDP local_port_base+i to offboard_port_base+i "
                    "(default 14580+i -> 14540+i, like PX4 SITL). Connect with e.g. "
                    "'quadswarm companion --mission M --vehicle Q1 --mavlink udpin:127.0.0.1:14540'. "
                    "Ctrl-C stops it.")
    sitl.add_argument("mission", type=Path)
    sclock = sitl.add_mutually_exclusive_group()
    sclock.add_argument("--speed", type=float, default=1.0, metavar="N",
                        help="N times real time (default 1: real time)")
    sclock.add_argument("--lockstep", action="store_true",
                        help="advance only when each connected companion has answered the latest telemetry")
    sitl.add_argument("--duration", type=float, default=None, metavar="S",
                      help="stop after S seconds of autopilot time (default: run until Ctrl-C)")
    sitl.add_argument("--port-base", type=int, default=None, metavar="PORT",
                      help="offboard ports PORT+i, sending from PORT+max(40, vehicles)+i "
                           "(default: the mission's sitl section, 14540 / 14580)")

    from companion.cli import add_arguments as companion_arguments
    comp = sub.add_parser("companion", help="fly one vehicle of a mission through a MAVLink endpoint",
                          description="The companion computer process: reads the autopilot over "
                                      "MAVLink, runs NSB and the saturated controller, streams "
                                      "SET_ATTITUDE_TARGET body rates + thrust. Works with the "
                                      "bundled SITL, PX4 and ArduPilot.")
    companion_arguments(comp)

    plot = sub.add_parser("plot", help="write the paper-style figures of a run directory",
                          description="Write PNGs into DIR: fig3_errors.png (position and velocity "
                                      "errors), fig4_attitude.png (attitude, body rates), "
                                      "fig5_paths_enu.png (3-D paths, ENU), fig6_pair_distances.png "
                                      "(pair distances with d), fig7_obstacle_distance.png (obstacle "
                                      "distance; with --compare, a second run as a second panel, e.g. "
                                      "saturated against regular NSB).")
    plot.add_argument("run_dir", type=Path, metavar="DIR")
    plot.add_argument("--compare", type=Path, default=None, metavar="DIR2",
                      help="a second run (e.g. the regular NSB, or the velocity-aware sphere) "
                           "compared in fig6 (minimum pair distance) and fig7")

    bench = sub.add_parser("bench", help="measure speed and memory; print a table, write JSON",
                           description="Physics step rate against RotorPy (extra 'bench'), batched "
                                       "physics, the full stack in lockstep, the real-time vehicle "
                                       "count with jitter, and memory. Asserts nothing.")
    bench.add_argument("--quick", action="store_true",
                       help="small sizes and short runs (under 2 minutes; what CI runs)")
    bench.add_argument("--only", default="abcde", metavar="PARTS",
                       help="which parts to run, e.g. 'ab' (default %(default)s)")
    bench.add_argument("--out", type=Path, default=None, metavar="FILE",
                       help="JSON file (default runs/bench-<UTC time>.json)")

    val = sub.add_parser("validate", help="check mission files and exit 0 if all are valid",
                         description="Validate mission files against the schema "
                                     "(companion/mission/schema.py); one line per bad file.")
    val.add_argument("files", type=Path, nargs="+", metavar="FILE")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "validate":
            return _validate(args)
        if args.command == "companion":
            from companion.cli import run as run_companion_cli
            return run_companion_cli(args)
        if args.command == "sitl":
            return _sitl(args)
        if args.command == "plot":
            return _plot(args.run_dir, args.compare)
        if args.command == "bench":
            return _bench(args)
        return _run(args)
    except BrokenPipeError:
        return EXIT_FAILED


def _bench(args) -> int:
    from rich.console import Console

    from sitl.bench import run_bench, table

    if not args.only or set(args.only) - set("abcde"):
        return _bad(f"quadswarm bench: --only: {args.only!r}: expected letters from 'abcde'")
    out = args.out
    if out is None:
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        out = Path("runs") / f"bench-{stamp}.json"
    console = Console(stderr=True)
    try:
        result = run_bench(quick=args.quick, parts=args.only, out_path=out,
                           echo=lambda m: console.print(f"[dim]{m}[/dim]"))
    except KeyboardInterrupt:
        print(f"quadswarm bench: interrupted; the parts measured so far are in {out}", file=sys.stderr)
        return EXIT_FAILED
    Console().print(table(result))
    print(f"written: {out}")
    return EXIT_PASSED


def _validate(args) -> int:
    from companion.mission import MissionError, load_mission

    code = EXIT_PASSED
    for f in args.files:
        try:
            m = load_mission(f)
        except MissionError as exc:
            print(exc, file=sys.stderr)
            code = EXIT_BAD_INPUT
        else:
            print(f"{f}: ok ({m.spec.name}, {len(m.vehicles)} vehicle(s), frame {m.spec.frame})")
    return code


def _prepare_out(args, name: str) -> Path:
    out = args.out
    if out is None:
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        out = Path("runs") / f"{name}-{stamp}"
    if out.exists() and not out.is_dir():
        raise SystemExit(_bad(f"{out}: --out: exists and is not a directory"))
    if out.is_dir() and any(out.iterdir()) and not args.overwrite:
        raise SystemExit(_bad(f"{out}: --out: directory exists and is not empty; "
                              f"choose another or pass --overwrite"))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SystemExit(_bad(f"{out}: --out: cannot create: {exc.strerror}"))
    return out


def _bad(msg: str) -> int:
    print(msg, file=sys.stderr)
    return EXIT_BAD_INPUT


def write_json_atomic(path: Path, data) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _run(args) -> int:
    import yaml

    from companion.mission import MissionError, load_mission

    try:
        mission = load_mission(args.mission)
    except MissionError as exc:
        return _bad(str(exc))
    if args.transport == "inproc":  # these need a link and companion processes
        from companion.mission.schema import PROCESS_FAULT_TYPES
        for i, f in enumerate(mission.spec.faults):
            if f.type in PROCESS_FAULT_TYPES:
                return _bad(f"{args.mission}: faults[{i}].type: {f.type!r} needs --transport mavlink "
                            f"(there is no link or companion process in-process)")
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
              f"{mission.spec.simulation.duration_s:g} s, transport {args.transport}) -> {out}",
              file=sys.stderr)
        if args.transport == "mavlink":
            from sitl.vehicle import kernels
            if kernels.rate_mode_tick_compiled is None:
                print("physics: the numpy path (numba is not installed; pip install -e '.[fast]' "
                      "for the compiled kernel, several times faster)", file=sys.stderr)
    extra = {}
    from sitl.runner.progress import RunProgress
    progress = RunProgress(mission, enabled=not quiet)
    with _sigterm_as_interrupt(), contextlib.closing(progress):
        if args.transport == "inproc":
            from sitl.runner.inproc import run_inproc
            result = run_inproc(mission, recorder, progress)
        else:
            from sitl.runner.mavlink_run import RunError, run_mavlink
            lockstep = args.speed is None
            try:
                result, counters = run_mavlink(mission, out / "mission.yaml", recorder,
                                               lockstep=lockstep, speed=args.speed or 1.0,
                                               port_base=args.port_base, report_dir=out,
                                               progress=progress)
            except (RunError, OSError) as exc:
                print(f"quadswarm run: {exc}", file=sys.stderr)
                write_json_atomic(out / "summary.json", {"mission": mission.spec.name, "passed": False,
                                                         "transport": args.transport, "failures": [str(exc)]})
                return EXIT_FAILED
            from sitl.vehicle import kernels
            extra = {"clock": "lockstep" if lockstep else f"speed {args.speed:g}", "links": counters,
                     "physics_backend": "numpy" if kernels.rate_mode_tick_compiled is None else "compiled"}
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
        _plot(out, None, quiet)
    return EXIT_PASSED if summary["passed"] else EXIT_FAILED


def _plot(run_dir: Path, compare: Path | None, quiet: bool = False) -> int:
    for d in [run_dir] + ([compare] if compare else []):
        if not (d / "mission.yaml").is_file():
            return _bad(f"{d}: not a run directory (no mission.yaml); expected the --out of quadswarm run")
    try:
        from sitl.runner.plots import make_figures
    except ImportError as exc:
        return _bad(f"quadswarm plot: needs matplotlib ({exc.name}); pip install 'quadswarm[plot]'")
    paths = make_figures(run_dir, compare)
    if not quiet:
        for p in paths:
            print(f"  wrote {p}", file=sys.stderr)
    return EXIT_PASSED


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM stops a run like Ctrl-C does: logs flushed, partial summary written."""
    def handler(signum, frame):
        raise KeyboardInterrupt
    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _sitl(args) -> int:
    from companion.mission import MissionError, load_mission
    from sitl.mavlink.server import SitlServer
    from sitl.ports import local_port_offset

    try:
        mission = load_mission(args.mission)
    except MissionError as exc:
        return _bad(str(exc))
    key = None
    if mission.spec.sitl.signing_key_file is not None:
        from companion.link.signing import SigningKeyError, load_key
        try:
            key = load_key(mission.spec.sitl.signing_key_file)
        except SigningKeyError as exc:
            return _bad(str(exc))
    try:
        server = SitlServer(mission, speed=args.speed, lockstep=args.lockstep,
                            offboard_port_base=args.port_base,
                            local_port_base=None if args.port_base is None else
                            args.port_base + local_port_offset(len(mission.vehicles)),
                            signing_key=key)
    except OSError as exc:
        return _bad(f"quadswarm sitl: cannot bind the MAVLink endpoints: {exc.strerror}")
    server.mission_t0 = 0.0  # standalone: faults are timed from boot
    for ep, v in zip(server.endpoints, mission.vehicles):
        print(f"{v.id}: system {ep.sysid}, MAVLink UDP {ep.sock.getsockname()[0]}:"
              f"{ep.sock.getsockname()[1]} -> {ep.peer[0]}:{ep.peer[1]}", file=sys.stderr)
    try:
        with _sigterm_as_interrupt():
            server.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    print(json.dumps({"sim_time_s": server.t, "links": server.counters()}), file=sys.stderr)
    return EXIT_PASSED


def _print_summary(s: dict, out: Path) -> None:
    w = sys.stderr
    print(f"{s['mission']}: {'PASSED' if s['passed'] else 'FAILED'}  sim {s['sim_time_s']:.1f} s in "
          f"{s['wall_time_s']:.2f} s wall ({s['real_time_factor']:.1f}x real time)", file=w)
    for vid, v in s["vehicles"].items():
        ttg = "-" if v["time_to_goal_s"] is None else f"{v['time_to_goal_s']:.1f} s"
        print(f"  {vid}: final error {v['final_error_m']:.3f} m, goal at {ttg}, max tilt "
              f"{v['max_tilt_deg']:.1f} deg, thrust {v['min_thrust_n']:.2f}..{v['max_thrust_n']:.2f} N", file=w)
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


if __name__ == "__main__":
    sys.exit(main())
