#!/usr/bin/env bash
# Robot head board: a Zenoh router (authentication + access control), the capture node and the
# actuator. Needs deploy/zenoh/credentials.txt (see credentials.example.txt) and
# deploy/zenoh/board.password holding the board user's password.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/quickstart.sh setup
exec .venv/bin/rgs up --profile board --config deploy/config/board.yaml \
  --zenoh-config deploy/zenoh/board-router.json5 --listen tcp/0.0.0.0:7447 "$@"
