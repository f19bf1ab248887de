#!/usr/bin/env bash
# Robot head board: a Zenoh router (authentication + deny-by-default access control), the capture
# node and the actuator. Needs deploy/zenoh/credentials.txt (see credentials.example.txt) and
# deploy/zenoh/board.password holding the board user's password.
#   bash deploy/board.sh                 router on tcp/0.0.0.0:7447 (deploy/zenoh/board-router.json5)
#   RGS_BOARD_TLS=1 bash deploy/board.sh mutual TLS for the PC on tls/0.0.0.0:7448, plain tcp only on
#                                        loopback for the board's own services
#                                        (deploy/zenoh/tls-router.example.json5, certificates in
#                                        deploy/zenoh/certs: deploy/make-test-certs.sh makes test ones)
# The router's --listen flags replace the config file's listen list, so every endpoint is named here.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${RGS_BOARD_TLS:-0}" = 1 ]; then
  zenoh_config=deploy/zenoh/tls-router.example.json5
  for f in ca.pem router.pem router.key; do
    [ -f "deploy/zenoh/certs/$f" ] || { echo "board.sh: deploy/zenoh/certs/$f missing (see deploy/make-test-certs.sh)" >&2; exit 2; }
  done
  endpoints=(--listen tcp/127.0.0.1:7447 --listen tls/0.0.0.0:7448 --connect tcp/127.0.0.1:7447)
else
  zenoh_config=deploy/zenoh/board-router.json5
  endpoints=(--listen tcp/0.0.0.0:7447)
fi
[ -f deploy/zenoh/credentials.txt ] || { echo "board.sh: deploy/zenoh/credentials.txt missing (see credentials.example.txt)" >&2; exit 2; }
bash deploy/quickstart.sh setup
exec .venv/bin/rgs up --profile board --config deploy/config/board.yaml \
  --zenoh-config "$zenoh_config" "${endpoints[@]}" "$@"
