#!/bin/sh
# Provision the boat's secrets (deploy/README.md "Keys"):
#   mavlink   the MAVLink 2 signing passphrase (random base64): the node hashes it with SHA-256
#             exactly as MAVProxy's `signing setup <passphrase>` does for the autopilot;
#   tls       the router's CA and certificate, and one *pinned* client certificate per identity
#             (self-signed, CN = the identity the router's access control uses); the router admits
#             exactly the certificates in tls/admitted.pem;
#   operator  an operator command key (interfaces/commands.md): operator/$OPERATOR_ID.key for the
#             station, and its line appended to operator-keys, the node's keyring;
#   revoke NAME   take client certificate NAME away: moved to tls/revoked/, admitted.pem rebuilt
#                 (then: systemctl reload asv-zenoh-router);
#   rotate NAME   revoke NAME and issue a new certificate for it;
#   all       mavlink + tls + operator.
#
#   sudo KEYDIR=/etc/asv-autonomy/keys ROUTER_IPS="127.0.0.1 192.168.2.10" \
#        sh deploy/bin/asv-provision-keys.sh [mavlink|tls|operator|revoke NAME|rotate NAME|all]
#
# Files are created 0600 (directories 0700) and, when run as root, owned by the service user
# ($ASV_USER, default asv).  Nothing is ever overwritten and no symlink is followed: an existing
# or dangling path, or a key whose certificate is missing, stops the script with a message.
set -eu
KEYDIR=${KEYDIR:-/etc/asv-autonomy/keys}
ROUTER_IPS=${ROUTER_IPS:-"127.0.0.1"}
ROUTER_DNS=${ROUTER_DNS:-"localhost"}
CLIENTS=${CLIENTS:-"asv-node asv-sensors asv-telemetry asv-operator asv-monitor"}
OPERATOR_ID=${OPERATOR_ID:-"operator-1"}
DAYS=${DAYS:-825}
CLIENT_DAYS=${CLIENT_DAYS:-365}
ASV_USER=${ASV_USER:-asv}
WHAT=${1:-all}
NAME=${2:-}
T="$KEYDIR/tls"

die() { echo "asv-provision-keys: $*" >&2; exit 1; }

case "$WHAT" in
  mavlink|tls|operator|all) ;;
  revoke|rotate) [ -n "$NAME" ] || die "$WHAT needs the certificate name (e.g. asv-operator)" ;;
  *) die "unknown action '$WHAT' (mavlink, tls, operator, revoke NAME, rotate NAME, all)" ;;
esac
case "$NAME$OPERATOR_ID" in
  *[!A-Za-z0-9_.-]*) die "names may hold only A-Z a-z 0-9 _ . -" ;;
esac

umask 077
for d in "$KEYDIR" "$T" "$T/revoked" "$KEYDIR/operator"; do
  [ -L "$d" ] && die "$d is a symlink; refusing to write through it"
  mkdir -p "$d"
  chmod 700 "$d"
done

fresh() {  # every path must be absent (no file, no symlink, dangling or not)
  for p in "$@"; do
    if [ -e "$p" ] || [ -L "$p" ]; then return 1; fi
  done
  return 0
}

rebuild_admitted() {  # the router trusts exactly these pinned client certificates
  tmp="$T/.admitted.pem.$$"
  fresh "$tmp" || die "$tmp exists"
  : > "$tmp"
  for c in "$T"/*.pem; do
    case "$(basename "$c")" in ca.pem|ca-key.pem|router.pem|router-key.pem|admitted.pem|*-key.pem) continue ;; esac
    [ -L "$c" ] && die "$c is a symlink; refusing to pin it"
    cat "$c" >> "$tmp"
  done
  [ -L "$T/admitted.pem" ] && die "$T/admitted.pem is a symlink"
  mv -f "$tmp" "$T/admitted.pem"
  echo "wrote $T/admitted.pem ($(grep -c 'BEGIN CERTIFICATE' "$T/admitted.pem") pinned client certificates)" >&2
}

issue_client() {  # NAME: a self-signed, pinned client certificate with CN NAME
  c="$T/$1.pem"; k="$T/$1-key.pem"
  if [ -e "$c" ] && [ -e "$k" ] && ! [ -L "$c" ] && ! [ -L "$k" ]; then
    echo "keep existing $c" >&2; return 0
  fi
  fresh "$c" "$k" || die "$1: $c or $k exists without the other (or is a symlink); move both away first"
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$CLIENT_DAYS" \
    -subj "/CN=$1" -keyout "$k" -out "$c" \
    -addext "basicConstraints=critical,CA:FALSE" -addext "keyUsage=critical,digitalSignature" \
    -addext "extendedKeyUsage=clientAuth" -addext "subjectAltName=DNS:$1" 2>/dev/null
  chmod 600 "$c" "$k"
  echo "wrote $c (CN=$1, pinned; sha256 $(openssl x509 -in "$c" -noout -fingerprint -sha256 | cut -d= -f2))" >&2
}

revoke_client() {
  c="$T/$1.pem"; k="$T/$1-key.pem"
  [ -e "$c" ] || die "no certificate $c to revoke"
  stamp=$(date -u +%Y%m%dT%H%M%SZ)
  mv "$c" "$T/revoked/$1.$stamp.pem"
  [ -e "$k" ] && rm -f "$k"
  echo "revoked $1 (moved to $T/revoked/$1.$stamp.pem)" >&2
}

if [ "$WHAT" = mavlink ] || [ "$WHAT" = all ]; then
  f="$KEYDIR/mavlink-signing.key"
  if fresh "$f"; then
    openssl rand -base64 33 > "$f"
    chmod 600 "$f"
    echo "wrote $f" >&2
  elif [ -L "$f" ]; then
    die "$f is a symlink; refusing to write the signing secret through it"
  else
    echo "keep existing $f" >&2
  fi
fi

if [ "$WHAT" = tls ] || [ "$WHAT" = all ]; then
  if fresh "$T/ca.pem" "$T/ca-key.pem"; then
    openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$DAYS" \
      -subj "/CN=asv-autonomy router CA" -keyout "$T/ca-key.pem" -out "$T/ca.pem" \
      -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
    echo "wrote $T/ca.pem (clients verify the router with it; keep $T/ca-key.pem offline)" >&2
  elif ! [ -e "$T/ca.pem" ] || [ -L "$T/ca.pem" ] || [ -L "$T/ca-key.pem" ]; then
    die "$T/ca.pem or ca-key.pem is missing or a symlink; move both away first"
  fi
  if fresh "$T/router.pem" "$T/router-key.pem"; then
    [ -e "$T/ca-key.pem" ] || die "issuing the router certificate needs $T/ca-key.pem back on this machine"
    san=""
    for ip in $ROUTER_IPS; do san="${san:+$san,}IP:$ip"; done
    for dns in $ROUTER_DNS; do san="${san:+$san,}DNS:$dns"; done
    fresh "$T/router.csr" "$T/router.ext" || die "$T/router.csr or router.ext exists"
    openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=asv-zenoh-router" \
      -keyout "$T/router-key.pem" -out "$T/router.csr" 2>/dev/null
    printf 'subjectAltName=%s\nextendedKeyUsage=serverAuth\nbasicConstraints=CA:FALSE\n' "$san" > "$T/router.ext"
    openssl x509 -req -in "$T/router.csr" -CA "$T/ca.pem" -CAkey "$T/ca-key.pem" -CAcreateserial \
      -days "$DAYS" -extfile "$T/router.ext" -out "$T/router.pem" 2>/dev/null
    rm -f "$T/router.csr" "$T/router.ext"
    echo "wrote $T/router.pem" >&2
  elif ! [ -e "$T/router.pem" ] || ! [ -e "$T/router-key.pem" ] || [ -L "$T/router.pem" ] || [ -L "$T/router-key.pem" ]; then
    die "$T/router.pem or router-key.pem exists without the other (or is a symlink); move both away first"
  fi
  for c in $CLIENTS; do
    case "$c" in *[!A-Za-z0-9_.-]*) die "client name '$c': only A-Z a-z 0-9 _ . -" ;; esac
    issue_client "$c"
  done
  rebuild_admitted
  chmod 600 "$T"/*.pem
fi

if [ "$WHAT" = revoke ] || [ "$WHAT" = rotate ]; then
  revoke_client "$NAME"
  [ "$WHAT" = rotate ] && issue_client "$NAME"
  rebuild_admitted
  echo "now reload the router so it takes effect: systemctl reload asv-zenoh-router" >&2
fi

if [ "$WHAT" = operator ] || [ "$WHAT" = all ]; then
  f="$KEYDIR/operator/$OPERATOR_ID.key"
  ring="$KEYDIR/operator-keys"
  [ -L "$f" ] && die "$f is a symlink; refusing to write the operator key through it"
  [ -L "$ring" ] && die "$ring is a symlink; refusing to write through it"
  if [ -e "$f" ]; then
    echo "keep existing $f" >&2
  elif [ -e "$ring" ] && grep -q "^$OPERATOR_ID " "$ring"; then
    die "$ring has a key $OPERATOR_ID but $f is missing; remove its line or choose another OPERATOR_ID"
  else
    line="$OPERATOR_ID $(openssl rand -hex 32)"
    echo "$line" > "$f"
    echo "$line" >> "$ring"
    chmod 600 "$f" "$ring"
    echo "wrote $f (copy it to the operator station) and added it to $ring (the node's [command] keys_file)" >&2
  fi
fi

if [ "$(id -u)" = 0 ] && id "$ASV_USER" >/dev/null 2>&1; then
  chown -R "$ASV_USER:$ASV_USER" "$KEYDIR"
  chown root:root "$T/ca-key.pem" 2>/dev/null || true
fi
