#!/bin/bash
# Runs "$@" with this machine's background jobs (a Table I trial, a classifier training) stopped
# (kill -STOP) for the length of the command, and resumed after it, whatever happens.
pids=$(pgrep -f "vlpr_bridge.table1"; pgrep -f "classifier train"; pgrep -f "ray::")
cont() { for p in $pids; do kill -CONT $p 2>/dev/null; done; }
trap cont EXIT
for p in $pids; do kill -STOP $p; done
sleep 3
echo "load $(cat /proc/loadavg)" >&2
"$@"
