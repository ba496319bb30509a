#!/bin/bash
# ArduCopter 4.7-dev (commit 90700977c5, local loopback/no-CAN patch), native sitl board,
# built-in multicopter model, one instance.
#
# usage: arducopter_sitl.sh [INSTANCE]     (INSTANCE defaults to 0)
#
# Runs in its own working dir ~/.cache/quadswarm/ardupilot-run/<INSTANCE> (eeprom.bin, logs/,
# terrain/ live there; eeprom is wiped at every start with -w). The process is exec'ed, so the
# launcher's PID is arducopter's PID.
#
# Ports for instance i (all bound to 127.0.0.1 by the patch):
#   SERIAL0 (MAVLink): tcp:127.0.0.1:5760+10*i   (client: tcp:127.0.0.1:5760+10*i)
#   SERIAL1, SERIAL2:  tcp 5762+10*i, 5763+10*i
#   RC in: udp 5501+10*i
#
# Environment (all optional):
#   ARDU_HOME     lat,lon,alt_m,heading_deg  (default -35.363261,149.165230,584,353)
#   ARDU_SPEEDUP  speed-up factor           (default 1)
#   ARDU_MODEL    SITL model                (default +)
#   ARDU_SYSID    MAVLink system id         (default INSTANCE+1, i.e. 1 for instance 0)
#   ARDU_RUN_ROOT base for working dirs     (default ~/.cache/quadswarm/ardupilot-run)
#   ARDU_SRC      ArduPilot tree            (default ~/.cache/quadswarm/ardupilot)
#   extra arguments after INSTANCE are passed to arducopter unchanged.
set -euo pipefail

i="${1:-0}"
[[ "$i" =~ ^[0-9]+$ ]] || { echo "usage: $0 [INSTANCE] [extra arducopter args]" >&2; exit 2; }
shift || true

SRC="${ARDU_SRC:-$HOME/.cache/quadswarm/ardupilot}"
BIN="$SRC/build/sitl/bin/arducopter"
RUN_ROOT="${ARDU_RUN_ROOT:-$HOME/.cache/quadswarm/ardupilot-run}"
WD="$RUN_ROOT/$i"
HOME_LOC="${ARDU_HOME:--35.363261,149.165230,584,353}"
SPEEDUP="${ARDU_SPEEDUP:-1}"
MODEL="${ARDU_MODEL:-+}"
SYSID="${ARDU_SYSID:-$((i + 1))}"

[ -x "$BIN" ] || { echo "arducopter binary not found: $BIN" >&2; exit 1; }

mkdir -p "$WD"
cd "$WD"
exec "$BIN" --model "$MODEL" --speedup "$SPEEDUP" -I"$i" -w --home "$HOME_LOC" \
    --defaults "$SRC/Tools/autotest/default_params/copter.parm" \
    --sysid "$SYSID" --serial0 tcp:0 "$@"
