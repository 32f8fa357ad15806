#!/usr/bin/env bash
# The third-party Python clients the compatibility tests run, in a venv under target/:
# OptiTrack's natnetsdk (tools/lab-emu/tests/natnetsdk.rs) and the MCAP reader
# (tests/mcap_readback.rs), and the ROS 2 side of spfc-bridge's tests (tools/bridge/tests,
# tests/ros2_bridge.rs): eclipse-zenoh, ROBOTIS's zenoh-ros2-sdk and rosbags, no ROS needed.
# Idempotent and quiet; the tests find target/py-venv/bin/python
# (or $SPFC_PYTHON).
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/py-venv
if "$venv/bin/python" -c 'import natnetsdk.NatNetClient, mcap, zenoh, zenoh_ros2_sdk, rosbags' 2>/dev/null; then
  exit 0
fi
python3 -m venv "$venv"
"$venv/bin/pip" install -q --disable-pip-version-check natnetsdk==4.1.1 mcap==1.6.0 \
  eclipse-zenoh==1.10.2 zenoh-ros2-sdk==0.1.8 rosbags==0.11.9
