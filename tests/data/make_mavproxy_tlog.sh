#!/bin/bash
# How tests/data/mavproxy-px4-sim.tlog was recorded (MAVProxy 1.8.75, pip install MAVProxy):
# mfswarm's simulator with 3 PX4-style vehicles, MAVProxy as the ground station writing its own
# telemetry log while an operator arms vehicle 1, takes off to 15 m, returns, sets a mode and
# lands it. Run from the repository root: bash tests/data/make_mavproxy_tlog.sh OUT_DIR
set -e
OUT=${1:?give an output directory}
mkdir -p "$OUT"
PY=${PY:-.venv/bin/python}
PORT=47555
$PY -m sim.mavsim -q --vehicles 3 --port-base 47400 --gcs udp:127.0.0.1:$PORT --speed 1 \
    > "$OUT/sim.out" 2>&1 &
SIM=$!
sleep 4
(sleep 16; echo "status"; sleep 1; echo "arm throttle"; sleep 4; echo "takeoff 15"; sleep 12
 echo "long MAV_CMD_NAV_RETURN_TO_LAUNCH"; sleep 5; echo "long MAV_CMD_DO_SET_MODE 1 4 6"
 sleep 4; echo "long MAV_CMD_NAV_LAND"; sleep 6) | \
  (cd "$OUT" && timeout -s INT 55 mavproxy.py --master=udpin:127.0.0.1:$PORT \
     --logfile="$OUT/mavproxy.tlog" --state-basedir="$OUT" --nowait \
     --default-modules="cmdlong,mode,arm,link") > "$OUT/mavproxy.out" 2>&1 || true
kill $SIM; wait $SIM || true
echo "$OUT/mavproxy.tlog"
