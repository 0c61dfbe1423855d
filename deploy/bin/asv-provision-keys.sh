#!/bin/sh
# Provision the boat's secrets (deploy/README.md "Keys"):
#   * the MAVLink 2 signing passphrase (random base64, not hex): the node hashes it with
#     SHA-256 exactly as MAVProxy's `signing setup <passphrase>` does for the autopilot;
#   * a private CA for Zenoh mutual TLS, the router's certificate and one client
#     certificate per identity (CN) used by the router's access control.
#
#   sudo KEYDIR=/etc/asv-autonomy/keys ROUTER_IPS="127.0.0.1 192.168.2.10" \
#        sh deploy/bin/asv-provision-keys.sh [mavlink|tls|all]
#
# Files are created 0600 (directories 0700) and, when run as root, owned by the
# service user ($ASV_USER, default asv).  Existing files are never overwritten:
# rotate by moving the old ones away first (README "Rotating keys").
set -eu
KEYDIR=${KEYDIR:-/etc/asv-autonomy/keys}
ROUTER_IPS=${ROUTER_IPS:-"127.0.0.1"}
ROUTER_DNS=${ROUTER_DNS:-"localhost"}
CLIENTS=${CLIENTS:-"asv-node asv-sensors asv-telemetry asv-operator asv-monitor"}
DAYS=${DAYS:-825}
ASV_USER=${ASV_USER:-asv}
WHAT=${1:-all}

umask 077
mkdir -p "$KEYDIR/tls"
chmod 700 "$KEYDIR" "$KEYDIR/tls"

new() {  # refuse to overwrite: a silently replaced key locks the boat out
  if [ -e "$1" ]; then echo "keep existing $1" >&2; return 1; fi
  return 0
}

if [ "$WHAT" = mavlink ] || [ "$WHAT" = all ]; then
  if new "$KEYDIR/mavlink-signing.key"; then
    openssl rand -base64 33 > "$KEYDIR/mavlink-signing.key"
    chmod 600 "$KEYDIR/mavlink-signing.key"
    echo "wrote $KEYDIR/mavlink-signing.key" >&2
  fi
fi

if [ "$WHAT" = tls ] || [ "$WHAT" = all ]; then
  T="$KEYDIR/tls"
  if new "$T/ca.pem"; then
    openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$DAYS" \
      -subj "/CN=asv-autonomy boat CA" -keyout "$T/ca-key.pem" -out "$T/ca.pem" \
      -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
    echo "wrote $T/ca.pem (keep $T/ca-key.pem offline once all certificates are issued)" >&2
  fi
  issue() {  # name CN subjectAltName extendedKeyUsage
    if new "$T/$1.pem"; then
      openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$2" \
        -keyout "$T/$1-key.pem" -out "$T/$1.csr" 2>/dev/null
      printf 'subjectAltName=%s\nextendedKeyUsage=%s\nbasicConstraints=CA:FALSE\n' "$3" "$4" > "$T/$1.ext"
      openssl x509 -req -in "$T/$1.csr" -CA "$T/ca.pem" -CAkey "$T/ca-key.pem" -CAcreateserial \
        -days "$DAYS" -extfile "$T/$1.ext" -out "$T/$1.pem" 2>/dev/null
      rm -f "$T/$1.csr" "$T/$1.ext"
      echo "wrote $T/$1.pem (CN=$2)" >&2
    fi
  }
  san=""
  for ip in $ROUTER_IPS; do san="${san:+$san,}IP:$ip"; done
  for dns in $ROUTER_DNS; do san="${san:+$san,}DNS:$dns"; done
  issue router asv-zenoh-router "$san" serverAuth
  for c in $CLIENTS; do issue "$c" "$c" "DNS:$c" clientAuth; done
  chmod 600 "$T"/*.pem
fi

if [ "$(id -u)" = 0 ] && id "$ASV_USER" >/dev/null 2>&1; then
  chown -R "$ASV_USER:$ASV_USER" "$KEYDIR"
  chown root:root "$KEYDIR/tls/ca-key.pem" 2>/dev/null || true
fi
