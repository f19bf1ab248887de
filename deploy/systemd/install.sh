#!/usr/bin/env bash
# Install the RGS unit for this machine: bash deploy/systemd/install.sh board|pc [--system]
#   default: a user unit in ~/.config/systemd/user (no root; run `loginctl enable-linger $USER`
#            once so it starts at boot without a login)
#   --system: /etc/systemd/system (root), WantedBy multi-user.target
# Prints the systemctl commands that enable and start it; RGS_UNIT_DIR overrides the folder.
set -euo pipefail
role=${1:-}
if [ "$role" != "board" ] && [ "$role" != "pc" ]; then
  echo "usage: $0 board|pc [--system]" >&2
  exit 2
fi
here=$(cd "$(dirname "$0")" && pwd)
rgs_dir=$(cd "$here/../.." && pwd)
if [ "${2:-}" = "--system" ]; then
  dir=${RGS_UNIT_DIR:-/etc/systemd/system}
  ctl="systemctl"
  target="multi-user.target"
else
  dir=${RGS_UNIT_DIR:-${XDG_CONFIG_HOME:-$HOME/.config}/systemd/user}
  ctl="systemctl --user"
  target="default.target"
fi
mkdir -p "$dir"
unit="$dir/rgs-$role.service"
sed -e "s|@RGS_DIR@|$rgs_dir|g" -e "s|^WantedBy=.*|WantedBy=$target|" "$here/rgs-$role.service" > "$unit"
echo "wrote $unit"
echo "enable and start it with: $ctl daemon-reload && $ctl enable --now rgs-$role.service"
echo "follow its log with:      journalctl${ctl#systemctl} -u rgs-$role.service -f"
