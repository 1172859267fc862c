#!/usr/bin/env bash
# The README's main job: set up (or reuse) the environment, start the node on the embedded MyoArm
# model, play the bundled recording through it, write an .rrd and print a summary.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$REPO"
bash scripts/setup_env.sh "$REPO/.venv"
export AMENT_PREFIX_PATH="$REPO/.venv"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-62}"
exec "$REPO/.venv/bin/wfs_demo" "$@"
