#!/bin/bash
# Perception's eval before and after the roll filter's offset spread changed (session 14):
# BEFORE_DIR holds `eval` built with roll_offset_sigma 0.35. From the repository root:
#   bash docs/session14/roll_offset.sh BEFORE_DIR [SEEDS...]   (default seeds 1 7)
# The lines of docs/session14/roll_offset.jsonl ("binary" before = 0.35, after = 0.7).
exec bash "$(dirname "$0")/../perception_ab.sh" "$@"
