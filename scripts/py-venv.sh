#!/usr/bin/env bash
# The third-party Python clients the compatibility tests run, in a venv under target/:
# OptiTrack's natnetsdk (tools/lab-emu/tests/natnetsdk.rs) and the MCAP reader
# (tests/mcap_readback.rs). Idempotent and quiet; the tests find target/py-venv/bin/python
# (or $SPFC_PYTHON).
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/py-venv
if "$venv/bin/python" -c 'import natnetsdk.NatNetClient, mcap' 2>/dev/null; then
  exit 0
fi
python3 -m venv "$venv"
"$venv/bin/pip" install -q --disable-pip-version-check natnetsdk==4.1.1 mcap==1.6.0
