#!/usr/bin/env bash
# The README's main job: set up (or reuse) the environment, start the node on the embedded MyoArm
# model, play the bundled recording through it, write an .rrd and print a summary.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$REPO"
bash scripts/setup_env.sh "$REPO/.venv"
export AMENT_PREFIX_PATH="$REPO/.venv"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# The demo's processes run on the demo's own domain (wfs_demo --domain-id, default 42 or
# $WFS_DEMO_DOMAIN_ID), never on $ROS_DOMAIN_ID: its /joint_states stay out of a ROS graph on this host.
exec "$REPO/.venv/bin/wfs_demo" "$@"
