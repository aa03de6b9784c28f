#!/usr/bin/env bash
# Test/demo certificates for the mutual-TLS deployment (deploy/secure/): one CA, a
# server certificate for the replay (the router) and one client certificate per role.
# The access-control rules (replay.toml) match the clients' common names.
#
#   deploy/secure/make-certs.sh OUT_DIR [HOST]    # HOST: the replay's name/IP (127.0.0.1)
#
# Real deployments should use their own PKI; keep the CA key offline.
set -euo pipefail
out=${1:?usage: make-certs.sh OUT_DIR [HOST]}
host=${2:-127.0.0.1}
mkdir -p "$out"; cd "$out"
san="subjectAltName=IP:127.0.0.1,DNS:localhost"
case "$host" in
  *[!0-9.]*) san="$san,DNS:$host" ;;
  127.0.0.1) ;;
  *) san="$san,IP:$host" ;;
esac
openssl req -x509 -newkey rsa:2048 -nodes -days 365 -subj "/CN=armada-test-ca" \
  -keyout ca.key -out ca.pem 2>/dev/null
issue() { # name ext
  openssl req -newkey rsa:2048 -nodes -subj "/CN=$1" -keyout "$1.key" -out "$1.csr" 2>/dev/null
  printf '%s\n' "$2" > "$1.ext"
  openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days 365 \
    -extfile "$1.ext" -out "$1.pem" 2>/dev/null
  rm -f "$1.csr" "$1.ext"
}
issue replay "$san
extendedKeyUsage=serverAuth,clientAuth"
# "actor": one certificate that every actor of a fleet may share (deploy/k8s/).
for role in learner actor actor-0 actor-1 actor-2 actor-3; do
  issue "$role" "extendedKeyUsage=clientAuth"
done
echo "certificates in $out: ca.pem, replay.{pem,key}, learner.{pem,key}, actor.{pem,key}, actor-N.{pem,key}"
