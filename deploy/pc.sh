#!/usr/bin/env bash
# PC: its own router (joins the board's router as user pc), perception, memory, reasoner and
# motion (join the PC's router on loopback).
# Set the board's address in deploy/config/pc.yaml (or pass --connect tcp/BOARD_IP:7447) and put
# the pc user's password in deploy/zenoh/pc.password.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/quickstart.sh setup
exec .venv/bin/rgs up --profile pc --config deploy/config/pc.yaml "$@"
