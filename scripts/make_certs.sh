#!/bin/sh
# Make a local CA and the certificates of a secured teleoperation link (for tests and docs only).
#
#   scripts/make_certs.sh DIR [SAN ...]
#
# Writes into DIR (created if needed), each key as PKCS#8 PEM (EC P-256, fast to make):
#   ca.pem, ca.key                 the local certificate authority
#   master.pem, master.key         CN=teleop-master, signed by the CA
#   slave.pem, slave.key           CN=teleop-slave, signed by the CA
#   intruder.pem, intruder.key     CN=teleop-intruder, signed by the same CA (a valid identity, no role)
#   rogue-ca.pem, rogue-ca.key     another CA
#   rogue.pem, rogue.key           CN=teleop-master, signed by the rogue CA (a stolen name, not our CA)
# Every leaf certificate is for both TLS server and client use (a Zenoh peer listens and connects) and names
# DNS:localhost, IP:127.0.0.1 and IP:::1, plus each extra SAN given (e.g. IP:10.0.0.2 DNS:slave.lab).
# Keys are made fresh each run; the certificates are valid for 30 days from now.
set -eu
if [ $# -lt 1 ]; then
    echo "usage: make_certs.sh DIR [SAN ...]   (SAN like IP:10.0.0.2 or DNS:host)" >&2
    exit 2
fi
dir=$1
shift
san="DNS:localhost,IP:127.0.0.1,IP:::1"
for extra in "$@"; do
    case $extra in
        IP:*|DNS:*) san="$san,$extra" ;;
        *) echo "make_certs.sh: error: SAN must look like IP:ADDRESS or DNS:NAME, got '$extra'" >&2; exit 2 ;;
    esac
done
OPENSSL=${OPENSSL:-openssl}
mkdir -p "$dir"
cd "$dir"
umask 077

key() {  # key FILE
    "$OPENSSL" genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null
}

ca() {  # ca NAME CN
    key "$1.key"
    "$OPENSSL" req -x509 -new -key "$1.key" -sha256 -days 30 -subj "/O=teleop-hil test/CN=$2" \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -out "$1.pem" 2>/dev/null
}

leaf() {  # leaf NAME CN CA
    key "$1.key"
    "$OPENSSL" req -new -key "$1.key" -subj "/O=teleop-hil test/CN=$2" -out "$1.csr" 2>/dev/null
    printf '%s\n' "basicConstraints=critical,CA:FALSE" "keyUsage=critical,digitalSignature" \
        "extendedKeyUsage=serverAuth,clientAuth" "subjectAltName=$san" > "$1.ext"
    "$OPENSSL" x509 -req -in "$1.csr" -CA "$3.pem" -CAkey "$3.key" -CAcreateserial -days 30 -sha256 \
        -extfile "$1.ext" -out "$1.pem" 2>/dev/null
    rm -f "$1.csr" "$1.ext"
}

ca ca "teleop-hil test CA"
ca rogue-ca "teleop-hil rogue CA"
leaf master teleop-master ca
leaf slave teleop-slave ca
leaf intruder teleop-intruder ca
leaf rogue teleop-master rogue-ca
rm -f ca.srl rogue-ca.srl
chmod 644 ./*.pem
echo "make_certs.sh: CA and certificates in $(pwd)"
