#!/usr/bin/env bash
# Install spfc on a robot's computer (Debian/Ubuntu with systemd), or into a scratch root.
#
#   sudo scripts/install.sh [--bin target/release/spfc] [--cable-serial SERIAL]
#                           [--vendor 0403] [--product 6015] [--root DIR]
#
# Puts the binary in /usr/local/bin, spfc@.service in /etc/systemd/system, the cable's udev
# rule in /etc/udev/rules.d, the rtprio/memlock limits in /etc/security/limits.d, an example
# agent file in /etc/spfc/, this README in /usr/local/share/doc/spfc, and /var/log/spfc. On
# the real system (no --root) it also creates the `spfc` system user (groups: dialout) and
# reloads systemd and udev. With --root DIR only the files are written under DIR (nothing else is touched):
# that is how tests/deploy_e2e.rs checks it. Re-running it updates in place (idempotent);
# existing agent files in /etc/spfc are never overwritten.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
bin="$here/target/release/spfc"
root=""
vendor="0403"
product="6015"
serial=""
while [ $# -gt 0 ]; do
  case "$1" in
    --bin) bin="$2"; shift 2 ;;
    --root) root="$2"; shift 2 ;;
    --vendor) vendor="$2"; shift 2 ;;
    --product) product="$2"; shift 2 ;;
    --cable-serial) serial="$2"; shift 2 ;;
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
    *) echo "install.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
hex4='^[0-9a-f]{4}$'
if ! [[ "$vendor" =~ $hex4 && "$product" =~ $hex4 ]]; then
  echo "install.sh: --vendor/--product: 4 lower-case hex digits as lsusb prints them, got $vendor:$product" >&2
  exit 2
fi
if ! [[ "$serial" =~ ^[A-Za-z0-9_.-]*$ ]]; then
  echo "install.sh: --cable-serial $serial: letters, digits, _ . - only" >&2
  exit 2
fi
if [ ! -x "$bin" ]; then
  echo "install.sh: no executable $bin (build it: cargo build --release, or pass --bin)" >&2
  exit 2
fi
if [ -z "$root" ] && [ "$(id -u)" -ne 0 ]; then
  echo "install.sh: run as root (or pass --root DIR to install into a scratch folder)" >&2
  exit 2
fi
pk="$here/packaging"
# What to do next, with the commands: the agent file and the formation's files from the lab
# folder (`spfc lab init`), each readable by the service's user, then the doctor and the unit.
next_steps() {
  cat <<NEXT
next, with robot N's files from the lab folder (spfc lab init LAB on the station's computer;
or edit /etc/spfc/robot.toml.example into /etc/spfc/robotN.toml):
  sudo install -m 640 -g spfc LAB/robotN.toml /etc/spfc/robotN.toml
  sudo install -m 640 -g spfc LAB/formation.toml LAB/station.pub /etc/spfc/
  sudo install -m 600 -o spfc -g spfc LAB/formation.key /etc/spfc/
  sudo -u spfc spfc doctor --config /etc/spfc/robotN.toml
  sudo systemctl enable --now spfc@robotN
(files in /etc/spfc must be readable by the spfc user: install -g spfc, not cp)
NEXT
}
install -d -m 0755 "$root/usr/local/bin" "$root/etc/systemd/system" "$root/etc/udev/rules.d" \
  "$root/etc/security/limits.d" "$root/usr/local/share/doc/spfc"
install -m 0755 "$bin" "$root/usr/local/bin/spfc"
install -m 0644 "$pk/spfc@.service" "$root/etc/systemd/system/spfc@.service"
install -m 0644 "$pk/limits.conf" "$root/etc/security/limits.d/spfc.conf"
install -m 0644 "$here/README.md" "$root/usr/local/share/doc/spfc/README.md"
match=""
if [ -n "$serial" ]; then
  match="ATTRS{serial}==\"$serial\", "
else
  echo "install.sh: no --cable-serial: any $vendor:$product adapter becomes /dev/create" >&2
fi
sed -e "s/@VENDOR@/$vendor/" -e "s/@PRODUCT@/$product/" -e "s/@SERIAL_MATCH@/$match/" \
  "$pk/70-spfc-create.rules" >"$root/etc/udev/rules.d/70-spfc-create.rules"
chmod 0644 "$root/etc/udev/rules.d/70-spfc-create.rules"
if [ -z "$root" ]; then
  if ! id spfc >/dev/null 2>&1; then
    useradd --system --home-dir /var/lib/spfc --create-home --shell /usr/sbin/nologin \
      --groups dialout spfc
  fi
  usermod -aG dialout spfc
fi
# /etc/spfc: readable by the agent only (key files live here).
install -d -m 0750 "$root/etc/spfc"
install -m 0640 "$pk/robot.toml.example" "$root/etc/spfc/robot.toml.example"
# The service's log folders (LogsDirectory=spfc/%i) go here; owned by spfc so that
# `sudo -u spfc spfc doctor` finds it writable before the first start.
install -d -m 0755 "$root/var/log/spfc"
if [ -z "$root" ]; then
  chgrp -R spfc /etc/spfc
  chown spfc:spfc /var/log/spfc
  if [ -d /run/systemd/system ]; then
    systemctl daemon-reload
  else
    echo "install.sh: systemd is not running here: no daemon-reload" >&2
  fi
  if udevadm control --reload 2>/dev/null; then
    udevadm trigger --subsystem-match=tty --action=add
  else
    echo "install.sh: udevd is not running: the rule applies from the next boot" >&2
  fi
  echo "installed $(/usr/local/bin/spfc --version)"
  next_steps
else
  echo "installed into $root (files only: no user, no systemctl, no udevadm)"
  next_steps
fi
