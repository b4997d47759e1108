#!/usr/bin/env bash
# The simulated UAV flights the tracking presets are tuned and scored on (issue 13):
#   tuning flights 311-316 + 411-416 (--preset uav and uav-pointrcnn were tuned on these only),
#   report flights 421-426 and 431-436 (nothing was tuned on them).
# Usage: bash benchmarks/uav_flights.sh OUT_DIR [CURBSIDE]
#   then e.g. curbside evaluate tracking --uav OUT_DIR/43{1..6} --config uav
set -euo pipefail
out="${1:?usage: uav_flights.sh OUT_DIR [curbside command]}"
cli="${2:-curbside}"
mkdir -p "$out"
for seed in 311 312 313 314 315 316 411 412 413 414 415 416 421 422 423 424 425 426 431 432 433 434 435 436; do
  [ -d "$out/$seed/velodyne" ] || "$cli" simulate uav --seed "$seed" --frames 100 --out "$out/$seed" -q
done
echo "flights in $out"
