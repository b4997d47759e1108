#!/usr/bin/env bash
# The simulated UAV flights the tracking presets are tuned and scored on (issue 13), 100 frames each:
#   tuning flights 311-316 + 411-416, and 471-482 (made in session 19 as tuning flights: --preset uav
#   is tuned on all 24; uav-pointrcnn on 311-316, 411-416 and 421-426);
#   flights 421-426 and 431-436 (sessions 15-17 compared presets on them: seen), 441-446 (scored in
#   sessions 17-19) and 451-456 (made in session 18, scored then; session 19 looked at their errors):
#   dev flights; 461-466 (made in session 19, scored once at its end); 491-496 (made in session 20 from a
#   git archive of da91111, scored once at its end: seen). Next unseen: 501-506.
# Usage: bash benchmarks/uav_flights.sh OUT_DIR [CURBSIDE] [SEED ...]
#   (no seeds: the tuning flights and 421-426, 431-436), then e.g.
#   curbside evaluate tracking --uav OUT_DIR/43{1..6} --config uav
set -euo pipefail
out="${1:?usage: uav_flights.sh OUT_DIR [curbside command] [SEED ...]}"
shift
cli="curbside"
if [ $# -gt 0 ] && ! [[ "$1" =~ ^[0-9]+$ ]]; then cli="$1"; shift; fi
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(311 312 313 314 315 316 411 412 413 414 415 416 421 422 423 424 425 426 431 432 433 434 435 436)
mkdir -p "$out"
for seed in "${seeds[@]}"; do
  [ -d "$out/$seed/velodyne" ] || "$cli" simulate uav --seed "$seed" --frames 100 --out "$out/$seed" -q
done
echo "flights in $out"
