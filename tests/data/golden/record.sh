#!/bin/sh
# Re-record the golden SITL flights replayed by tests/integration/test_replay_golden.py.
# Run from the repository root: sh tests/data/golden/record.sh
# Each flight writes flight.tlog (what the companion received and sent), flight.meta.json (its
# options) and summary.json (its --json summary). The per-tick table is not kept: replay rebuilds it.
set -u
G=tests/data/golden
for d in nominal gust geofence loss; do rm -rf "$G/$d"; done
python -m flightctl --profile short --record $G/nominal --json $G/nominal/summary.json
python -m flightctl --profile short --set sim.wind.kind=gust --set sim.wind.gust_start_s=5 --record $G/gust --json $G/gust/summary.json
python -m flightctl --profile short --geofence-radius 0.5 --record $G/geofence --json $G/geofence/summary.json
python -m flightctl --profile short --realtime --set sitl.faults.uplink_loss=0.2 --set sitl.faults.downlink_loss=0.2 \
  --set sitl.faults.jitter_s=0.02 --record $G/loss --json $G/loss/summary.json
rm -f $G/*/flight.csv
ls -l $G/*/
