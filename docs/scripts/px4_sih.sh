#!/bin/bash
# PX4 v1.15.4 SITL with the SIH simulator (airframe 10040 sihsim_quadx), one instance.
#
# usage: px4_sih.sh [INSTANCE]        (INSTANCE defaults to 0)
#
# Each instance runs in its own fresh working dir ~/.cache/quadswarm/px4-run/<INSTANCE>
# (wiped and recreated on every start: no parameters*.bson, no dataman, so every start
# has fresh parameters). The process is exec'ed, so the launcher's PID is px4's PID.
#
# Ports for instance i (all UDP, bound to 127.0.0.1 with the local loopback patch):
#   offboard/API link: local 14580+i  -> sends to 127.0.0.1:14540+i  (client: udpin:127.0.0.1:14540+i)
#                      (PX4 itself uses 14549 as remote for i > 9)
#   GCS link:          local 18570+i  -> sends to 127.0.0.1:14550
#   MAV_SYS_ID = i+1, component 1.
#
# Environment:
#   PX4_SIM_SPEED_FACTOR=N   run N times faster than real time (passed through to PX4)
#   SIH_LOC_LAT0, SIH_LOC_LON0  start latitude/longitude; either decimal degrees (e.g. 47.397742)
#                            or PX4's integer 1e-7 degrees (e.g. 473977420). Default: PX4's
#                            SIH default 45.4671160, -73.7578370.
#   PX4_RUN_ROOT             base dir for working dirs (default ~/.cache/quadswarm/px4-run)
#   PX4_BUILD_DIR            build dir (default ~/.cache/quadswarm/px4/build/px4_sitl_sih)
#   PX4_PARAM_OVERRIDES      extra "NAME=VALUE ..." set after the parameters below (experiments)
#
# Parameters set on every start (docs/real_autopilots.md says why; a user sets the same
# on a vehicle): see PARAMS below. They go into a px4-rc.params that PX4's rcS sources
# after the airframe's defaults (rcS looks it up in PATH, before its own empty one).
set -euo pipefail

i="${1:-0}"
[[ "$i" =~ ^[0-9]+$ ]] || { echo "usage: $0 [INSTANCE]" >&2; exit 2; }

BUILD="${PX4_BUILD_DIR:-$HOME/.cache/quadswarm/px4/build/px4_sitl_sih}"
RUN_ROOT="${PX4_RUN_ROOT:-$HOME/.cache/quadswarm/px4-run}"
WD="$RUN_ROOT/$i"

[ -x "$BUILD/bin/px4" ] || { echo "px4 binary not found: $BUILD/bin/px4" >&2; exit 1; }

# fresh rootfs copy for this instance
rm -rf "$WD"
mkdir -p "$WD"
# copy the build's rootfs (without parameters, dataman and logs of earlier runs);
# etc is (re)linked by px4 itself to $BUILD/etc
( cd "$BUILD/rootfs" && find . -mindepth 1 -maxdepth 1 \
    ! -name 'parameters*.bson' ! -name dataman ! -name log ! -name etc ! -name eeprom ! -name test_data ! -name 'param_import_fail*' \
    -exec cp -a {} "$WD"/ \; ) 2>/dev/null || true
rm -f "$WD"/parameters*.bson "$WD"/dataman

# degrees -> PX4 int32 1e-7 degrees (SIH_LOC_LAT0/LON0 are INT32 in v1.15)
to_e7() {
    case "$1" in
        *.*) awk -v d="$1" 'BEGIN { v = d * 1e7; printf "%d\n", (v < 0 ? v - 0.5 : v + 0.5) }' ;;
        *)   echo "$1" ;;
    esac
}
# px4-rc.simulator does "param set SIH_LOC_LAT0 ${PX4_HOME_LAT}" (and LON) when set
if [ -n "${SIH_LOC_LAT0:-}" ]; then export PX4_HOME_LAT="$(to_e7 "$SIH_LOC_LAT0")"; fi
if [ -n "${SIH_LOC_LON0:-}" ]; then export PX4_HOME_LON="$(to_e7 "$SIH_LOC_LON0")"; fi
PARAMS=(
    # Height: SIH's barometer is good (1 Pa noise, no drift) and its GPS altitude has 0.5 m of
    # white noise; with EKF2_HGT_REF GPS (1, the default) EKF2's height wandered by metres
    # against SIH's truth. Baro as the reference, with its real noise (EKF2_BARO_NOISE 3.5 m
    # by default, which left the estimate wandering 1 m on the ground even on baro).
    EKF2_HGT_REF=0
    EKF2_BARO_NOISE=0.1
    # SIH's accelerometer has white noise only (0.5/1.7/1.4 m/s^2), no bias: EKF2's
    # accelerometer-bias states wandered to 0.2-0.4 m/s^2 and took the tilt estimate 1.5-3.5 deg
    # off the truth (0.3-0.66 m/s^2 of unmodelled horizontal acceleration for the companion).
    # Gyro bias and gravity fusion stay on. (On a real vehicle: calibrate, keep bit 1.)
    EKF2_IMU_CTRL=5
    # SIH's GPS has no delay (it samples the truth); PX4's default assumes 110 ms.
    EKF2_GPS_DELAY=0
)
mkdir -p "$WD/rc"
{
    echo '#!/bin/sh'
    for kv in "${PARAMS[@]}" ${PX4_PARAM_OVERRIDES:-}; do
        [[ "$kv" =~ ^[A-Z0-9_]+=[-+.0-9eE]+$ ]] || { echo "px4_sih.sh: bad parameter '$kv' (NAME=VALUE)" >&2; exit 2; }
        echo "param set ${kv%%=*} ${kv#*=}"
    done
} > "$WD/rc/px4-rc.params" || exit 2
export PATH="$WD/rc:$PATH"
cd "$WD"
export PX4_SYS_AUTOSTART=10040 PX4_SIM_MODEL=sihsim_quadx PX4_SIMULATOR=sihsim
exec "$BUILD/bin/px4" -d -i "$i" "$BUILD/etc"
