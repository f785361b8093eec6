#!/usr/bin/env bash
# Certificates for a run's secure links (`--tls-ca`, `--tls-cert`, `--tls-key`), with
# openssl: one CA for the lab, a certificate for the run's host and one per controller.
#
#   scripts/make-certs.sh ca DIR                  DIR/ca.pem, DIR/ca.key
#   scripts/make-certs.sh cert DIR NAME [IP...]   DIR/NAME.pem, DIR/NAME.key, signed by
#                                                 DIR/ca; common name NAME; valid as a
#                                                 server for every IP given, and only those
#
# DAYS=N sets a certificate's validity (default 825; the tests make an expired one with
# DAYS=-1). The run's certificate needs the IP the supervisor listens on (controllers
# check it: give it to no other certificate, or its holder could pose as the run; add
# 127.0.0.1 for a run on loopback or behind a relay); a controller's needs no IP and the
# name the supervisor is told (--controller-name, default cmm-controller). Keys are
# ECDSA P-256, readable only by their owner; the CA's key signs every certificate of the
# lab: keep it off the machines that run.
set -euo pipefail

usage() { sed -n '2,16p' "$0" >&2; exit 2; }
[ $# -ge 2 ] || usage
what=$1 dir=$2
mkdir -p "$dir"
umask 077

case $what in
ca)
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$dir/ca.key" 2>/dev/null
    openssl req -x509 -new -key "$dir/ca.key" -subj "/CN=cmm-loop CA" -days 3650 -out "$dir/ca.pem" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign"
    chmod 644 "$dir/ca.pem"
    ;;
cert)
    [ $# -ge 3 ] || usage
    name=$3
    shift 3
    [ -f "$dir/ca.pem" ] && [ -f "$dir/ca.key" ] || { echo "make-certs: no CA in $dir (run: $0 ca $dir)" >&2; exit 2; }
    case $name in *[!A-Za-z0-9_.-]*|'') echo "make-certs: NAME = '$name': expected [A-Za-z0-9_.-]+" >&2; exit 2 ;; esac
    san=""
    for ip in "$@"; do san="${san:+$san,}IP:$ip"; done
    ext=$(mktemp)
    trap 'rm -f "$ext" "$dir/$name.csr"' EXIT
    printf '%s\n' "basicConstraints=critical,CA:FALSE" "keyUsage=critical,digitalSignature" >"$ext"
    if [ -n "$san" ]; then
        printf '%s\n' "extendedKeyUsage=serverAuth,clientAuth" "subjectAltName=$san" >>"$ext"
    else
        printf '%s\n' "extendedKeyUsage=clientAuth" >>"$ext"
    fi
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$dir/$name.key" 2>/dev/null
    openssl req -new -key "$dir/$name.key" -subj "/CN=$name" -out "$dir/$name.csr"
    openssl x509 -req -in "$dir/$name.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" -CAcreateserial \
        -days "${DAYS:-825}" -extfile "$ext" -out "$dir/$name.pem" 2>/dev/null
    chmod 644 "$dir/$name.pem"
    ;;
*) usage ;;
esac
