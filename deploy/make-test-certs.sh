#!/usr/bin/env bash
# Test certificates for the board router's mutual TLS: a test CA, the router's certificate and
# one client certificate per name, all X.509 v3, written into FOLDER.
#   bash deploy/make-test-certs.sh FOLDER [CLIENT ...]      (clients default: pc board viewer)
# FOLDER/ca.pem, FOLDER/router.pem + router.key (SAN: localhost, 127.0.0.1 and $RGS_CERT_HOSTS,
# e.g. RGS_CERT_HOSTS="DNS:board.local,IP:192.168.1.20"), FOLDER/<client>.pem + <client>.key
# (common name = the client's name). For tests and a first bring-up only: use your own CA on a
# robot that leaves the lab.
set -euo pipefail
if [ $# -lt 1 ]; then
  echo "usage: $0 FOLDER [CLIENT ...]" >&2
  exit 2
fi
out=$1
shift
clients=("$@")
[ ${#clients[@]} -gt 0 ] || clients=(pc board viewer)
command -v openssl >/dev/null || { echo "$0: openssl not found" >&2; exit 2; }
mkdir -p "$out"
cd "$out"
days=${RGS_CERT_DAYS:-365}
san="DNS:localhost,IP:127.0.0.1${RGS_CERT_HOSTS:+,$RGS_CERT_HOSTS}"

openssl req -x509 -newkey rsa:2048 -nodes -days "$days" -subj "/CN=RGS test CA" \
  -keyout ca.key -out ca.pem -addext "basicConstraints=critical,CA:TRUE" \
  -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null

sign() { # name, extensions
  local name=$1 ext=$2
  openssl req -newkey rsa:2048 -nodes -subj "/CN=$name" -keyout "$name.key" -out "$name.csr" 2>/dev/null
  printf '%s\n' "$ext" > "$name.ext"
  openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days "$days" \
    -extfile "$name.ext" -out "$name.pem" 2>/dev/null
  rm -f "$name.csr" "$name.ext"
}

sign router "basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth
subjectAltName=$san"
for name in "${clients[@]}"; do
  sign "$name" "basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=clientAuth
subjectAltName=DNS:$name"
done
rm -f ca.srl
chmod 600 ./*.key
echo "certificates in $(pwd): ca.pem router.pem ${clients[*]/%/.pem}"
