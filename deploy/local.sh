#!/usr/bin/env bash
# Everything on one machine with a simulated head and a scenario as the camera and microphone.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/quickstart.sh setup
exec .venv/bin/rgs up --profile local --config deploy/config/local.yaml "$@"
