#!/bin/bash
# Perception on frames rendered with the wire's passes added (session 13) against the previous
# renderer: BEFORE_DIR holds `eval` built at the commit before the change (48b5361). From the
# repository root:
#   bash docs/session13/render_passes.sh BEFORE_DIR [SEEDS...]   (default seeds 1 7)
# The lines of docs/session13/render_passes.jsonl (their "renderer" key is now "binary").
exec bash "$(dirname "$0")/../perception_ab.sh" "$@"
