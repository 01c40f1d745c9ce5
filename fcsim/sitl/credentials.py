"""Make an instance's zenoh credentials (firmware_py.zenoh_auth reads them): a fresh random password per role,
zenoh's dictionary files, and, for two hosts, a certificate authority of the instance's own with a certificate per
process. The directory is the user's alone (0700), every file 0600. `fcsim sitl` makes them at start and removes
them at its end; for processes started by hand (two hosts):

    python -m fcsim.sitl.credentials DIR [--tls]        # then copy DIR to the other host (scp -rp)

TLS needs the `cryptography` package (pip install cryptography).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import os
import secrets
import shutil
import sys
from pathlib import Path

from firmware_py.zenoh_auth import ACCEPTS, CA_FILE, CREDENTIALS_FILE, FORMAT, VERSION, Role

TLS_DAYS = 30


def _write_private(path: Path, data: bytes) -> None:
    """Write a file only this user can read, atomically: a reader sees the old file or the whole new one, never a
    part (created 0600 beside it, then renamed over it: never readable by others, not even for a moment)."""
    partial = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(partial, 0o600)  # an existing file keeps its mode through O_CREAT
    os.replace(partial, path)


def create(directory: Path, tls: bool = False) -> Path:
    """Fill `directory` (made 0700 if missing) with fresh credentials; returns it. OSError if it cannot be written.
    The credentials file comes last: once a reader finds it, every other file is there (`fcsim health`, started
    beside `fcsim sitl`, waits for it)."""
    for folder in (directory.parent, directory):  # the parent too: fcsim-<uid> in the runtime directory
        folder.mkdir(mode=0o700, exist_ok=True)
    os.chmod(directory, 0o700)
    passwords = {role: secrets.token_urlsafe(32) for role in Role}
    for role, accepted in ACCEPTS.items():
        lines = "".join(f"{r.user}:{passwords[r]}\n" for r in accepted)
        _write_private(directory / f"{role.value}.users", lines.encode())
    if tls:
        _create_tls(directory)
    doc = {"format": FORMAT, "version": VERSION, "users": {r.value: pw for r, pw in passwords.items()}}
    _write_private(directory / CREDENTIALS_FILE, json.dumps(doc, indent=2).encode())
    return directory


def remove(directory: Path) -> None:
    """Remove the credentials fcsim sitl made (the whole directory)."""
    shutil.rmtree(directory, ignore_errors=True)


def _create_tls(directory: Path) -> None:
    """An instance CA (its key is not kept) and one certificate per role, signed by it, for mutual TLS."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.UTC)

    def name(common: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common)])

    def builder(subject: str, issuer: str, public_key) -> x509.CertificateBuilder:
        return (x509.CertificateBuilder().subject_name(name(subject)).issuer_name(name(issuer))
                .public_key(public_key).serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=TLS_DAYS)))

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = f"fcsim instance CA {secrets.token_hex(4)}"
    ca = (builder(ca_name, ca_name, ca_key.public_key())
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .sign(ca_key, hashes.SHA256()))
    _write_private(directory / CA_FILE, ca.public_bytes(serialization.Encoding.PEM))
    for role in Role:
        key = ec.generate_private_key(ec.SECP256R1())
        # rustls wants a subject alternative name; the processes do not check it (see zenoh_auth.session_config).
        cert = (builder(f"fcsim-{role.value}", ca_name, key.public_key())
                .add_extension(x509.SubjectAlternativeName([x509.DNSName(f"fcsim-{role.value}")]), critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .sign(ca_key, hashes.SHA256()))
        _write_private(directory / f"{role.value}.pem", cert.public_bytes(serialization.Encoding.PEM))
        _write_private(directory / f"{role.value}.key", key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fcsim.sitl.credentials", description=__doc__.splitlines()[0])
    p.add_argument("directory", type=Path, help="where to write them (made 0700)")
    p.add_argument("--tls", action="store_true", help="also a CA and certificates for mutual TLS (two hosts)")
    args = p.parse_args(argv)
    try:
        create(args.directory, tls=args.tls)
    except ImportError:
        print("error: --tls needs the cryptography package (pip install cryptography)", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: cannot write {args.directory}: {exc}", file=sys.stderr)
        return 2
    with contextlib.suppress(OSError):
        print(f"zenoh credentials in {args.directory}" + (" (with TLS certificates)" if args.tls else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
