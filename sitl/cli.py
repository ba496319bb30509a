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
                    "sitl/series.py for the columns) and DIR/mission.yaml (the mission as run, "
                    "every default filled in).",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("mission", type=Path, help="mission YAML file (see mission_configs/)")
    run.add_argument("--transport", choices=["inproc"], default="inproc",
                     help="inproc: dynamics and control coupled in one process, torque level "
                          "(the golden reference); default: %(default)s")
    run.add_argument("--out", type=Path, default=None, metavar="DIR",
                     help="output directory; default: a new runs/<mission>-<UTC time>/. "
                          "An existing non-empty DIR is refused unless --overwrite")
    run.add_argument("--overwrite", action="store_true", help="allow writing into an existing non-empty DIR")
    out = run.add_mutually_exclusive_group()
    out.add_argument("--quiet", action="store_true", help="print nothing but errors")
    out.add_argument("--json", action="store_true", help="print only summary.json to stdout")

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
        return _run(args)
    except BrokenPipeError:
        return EXIT_FAILED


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
    out = _prepare_out(args, mission.spec.name)
    (out / "mission.yaml").write_text(
        f"# {args.mission} as run, every default filled in\n"
        + yaml.safe_dump(mission.spec.model_dump(mode="json"), sort_keys=False), encoding="utf-8")

    from sitl.inproc import run_inproc
    from sitl.series import SeriesRecorder
    from sitl.summary import summarize

    recorder = SeriesRecorder(out, mission.vehicle_ids, mission.obstacles)
    if not (args.quiet or args.json):
        print(f"running {mission.spec.name} ({len(mission.vehicles)} vehicle(s), "
              f"{mission.spec.simulation.duration_s:g} s, transport {args.transport}) -> {out}",
              file=sys.stderr)
    with _sigterm_as_interrupt():
        result = run_inproc(mission, recorder)
    summary = summarize(mission, result.series, args.transport, result.wall_time_s, result.interrupted)
    write_json_atomic(out / "summary.json", summary)
    if args.json:
        print(json.dumps(summary, indent=2))
    elif not args.quiet:
        _print_summary(summary, out)
    return EXIT_PASSED if summary["passed"] else EXIT_FAILED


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


def _print_summary(s: dict, out: Path) -> None:
    w = sys.stderr
    print(f"{s['mission']}: {'PASSED' if s['passed'] else 'FAILED'}  sim {s['sim_time_s']:.1f} s in "
          f"{s['wall_time_s']:.2f} s wall ({s['real_time_factor']:.1f}x real time)", file=w)
    for vid, v in s["vehicles"].items():
        ttg = "-" if v["time_to_goal_s"] is None else f"{v['time_to_goal_s']:.1f} s"
        print(f"  {vid}: final error {v['final_error_m']:.3f} m, goal at {ttg}, max tilt "
              f"{v['max_tilt_deg']:.1f} deg, thrust {v['min_thrust_n']:.2f}..{v['max_thrust_n']:.2f} N", file=w)
    if s["pairs"]:
        name, p = min(s["pairs"].items(), key=lambda kv: kv[1]["min_distance_m"] - kv[1]["initial_distance_m"] * 1e-9)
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
