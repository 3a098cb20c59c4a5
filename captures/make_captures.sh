#!/usr/bin/env bash
# Regenerates the sample captures of this folder from the reference controller:
#   sim-scenarios.mcap       certify's recording of the named scenarios against the clean sim
#   sim-calc-early.pcapng    a real loopback capture (dumpcap) of the same scenarios against a sim
#                            with the calc-early defect (0x4810 reports success with < 3 points)
# Needs: the package installed, and tshark's dumpcap (root, or a user allowed to capture on lo).
set -euo pipefail
cd "$(dirname "$0")"
port=${PORT:-16001}

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
proto-probe certify --phases scenarios --seed 1 --quiet --record sim-scenarios.mcap

proto-probe sim --port "$port" --fault calc-early --idle-timeout 2 > /dev/null &
sim=$!
dumpcap -q -i lo -f "tcp port $port" -w sim-calc-early.pcapng &
cap=$!
sleep 2
proto-probe certify "127.0.0.1:$port" --phases scenarios --seed 1 --quiet --idle 3 \
  --record "$tmp/faulty.mcap" || true
sleep 1
kill -INT "$cap"; wait "$cap" || true
kill -TERM "$sim"; wait "$sim" || true
ls -l sim-scenarios.mcap sim-calc-early.pcapng
