"""Who may talk to an fcsim instance over zenoh: zenoh's own user/password authentication, access control and
(between hosts) mutual TLS, configured from an instance's credential directory.

The directory (made fresh per instance by the launcher, fcsim.sitl.credentials; mode 0700, files 0600) holds
`credentials.json` {"format": "fcsim-zenoh-credentials", "version": 1, "users": {ROLE: password}} and one zenoh
dictionary file per listening role (`<role>.users`, "user:password" lines: who may connect to it). Optional TLS
files beside them: `ca.pem` (the instance's own certificate authority), `<role>.pem` and `<role>.key`.

What each role may do (zenoh access control, by the authenticated user name):
  physics   listens; accepts `fc` and `observer`. The flight controller may put actuators, faults and events;
            an observer may put nothing. Both may subscribe. Everything else (any other user, any other message or
            key) is denied.
  fc        connects to the physics (it opens that link, so zenoh knows no user name for it) and listens for
            observers (and, for a fuzzer or a test standing in for it, `physics`); an observer may put nothing.
  observer  connects to either (the health check, tests, tools): reads, never writes.
A peer without the credentials cannot open a session with either process at all (zenoh closes the link during
its handshake), so it can neither publish nor subscribe. See docs/security.md.
"""

from __future__ import annotations

import json
import os
import stat
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

CREDENTIALS_FILE = "credentials.json"
FORMAT = "fcsim-zenoh-credentials"
VERSION = 1
CA_FILE = "ca.pem"
# A payload larger than this is dropped by the inboxes unread (the largest fcsim frame, an EVENT, is ~1.1 kB).
# zenoh 1.10's transport.link.rx.max_message_size does not bound the low-latency transport (measured).
MAX_MESSAGE_BYTES = 64 * 1024


class Role(Enum):
    PHYSICS = "physics"
    FC = "fc"
    OBSERVER = "observer"

    @property
    def user(self) -> str:
        return self.value


# Who may connect to a listening role (its dictionary file).
ACCEPTS = {Role.PHYSICS: (Role.FC, Role.OBSERVER), Role.FC: (Role.PHYSICS, Role.OBSERVER)}
# Topics each role may publish to the other process.
PUBLISHES = {Role.PHYSICS: ("sensors", "truth"), Role.FC: ("actuators", "faults", "events"), Role.OBSERVER: ()}
TOPICS = ("sensors", "actuators", "faults", "events", "truth")


class CredentialError(RuntimeError):
    """Credentials missing, unreadable or not private (the message says which and where)."""


class CredentialsMissing(CredentialError):
    """No credentials (yet) in the directory: the launcher may still be making them."""


@dataclass(frozen=True)
class Credentials:
    directory: Path
    passwords: dict[Role, str]

    def dictionary_file(self, role: Role) -> Path:
        return self.directory / f"{role.value}.users"

    def tls_files(self, role: Role) -> tuple[Path, Path, Path] | None:
        """(CA certificate, this role's certificate, its private key), or None where the directory has no TLS."""
        files = (self.directory / CA_FILE, self.directory / f"{role.value}.pem", self.directory / f"{role.value}.key")
        return files if all(f.exists() for f in files) else None


def runtime_dir() -> Path:
    """This user's directory for an instance's sockets and credentials: $XDG_RUNTIME_DIR or the temporary
    directory, then fcsim-<uid>."""
    import tempfile

    return Path(os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir()) / f"fcsim-{os.getuid()}"


def default_directory(instance: int) -> Path:
    """Where an instance's credentials are: $FCSIM_ZENOH_CREDENTIALS if set, else <runtime dir>/instance-N."""
    given = os.environ.get("FCSIM_ZENOH_CREDENTIALS")
    return Path(given) if given else runtime_dir() / f"instance-{instance}"


def _check_private(path: Path) -> None:
    """CredentialError unless `path` belongs to this user and nobody else can read it."""
    info = path.stat()
    if info.st_uid != os.getuid() or stat.S_IMODE(info.st_mode) & 0o077:
        raise CredentialError(f"{path} must belong to this user and be readable by it alone (mode "
                              f"{stat.S_IMODE(info.st_mode):o}); refusing to use it")


def load(directory: Path) -> Credentials:
    """The credentials in `directory`; CredentialError with a one-line reason if absent, malformed or readable by
    others."""
    path = directory / CREDENTIALS_FILE
    try:
        _check_private(directory)
        _check_private(path)
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise CredentialsMissing(f"no zenoh credentials in {directory} (fcsim sitl makes them per instance; for "
                              "processes started by hand: python -m fcsim.sitl.credentials DIR)") from None
    except (OSError, ValueError) as exc:
        raise CredentialError(f"cannot read the zenoh credentials {path}: {exc}") from None
    users = doc.get("users") if isinstance(doc, dict) and doc.get("format") == FORMAT else None
    if doc.get("version") != VERSION or not isinstance(users, dict):
        raise CredentialError(f"{path} is not an {FORMAT} version {VERSION} file")
    try:
        passwords = {role: str(users[role.value]) for role in Role}
    except KeyError as exc:
        raise CredentialError(f"{path} has no password for {exc.args[0]}") from None
    return Credentials(directory, passwords)


def _rule(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


WRITES = ["put", "delete", "query", "reply", "declare_queryable", "liveliness_token", "liveliness_query"]


def access_control(role: Role, instance: int) -> dict:
    """zenoh's access_control section for a process of `role` serving `instance` (see the module docstring)."""
    def keys(topics) -> list[str]:
        return [f"fcsim/{instance}/{t}" for t in topics]

    if role is Role.PHYSICS:  # every transport here was accepted: its user name is known
        return {
            "enabled": True,
            "default_permission": "deny",
            "rules": [
                _rule("fc publishes", "ingress", ["put"], keys(PUBLISHES[Role.FC])),
                _rule("physics publishes", "egress", ["put"], keys(PUBLISHES[Role.PHYSICS])),
                _rule("subscribe in", "ingress", ["declare_subscriber"], keys(TOPICS)),
                _rule("subscribe out", "egress", ["declare_subscriber"], keys(TOPICS)),
            ],
            "subjects": [{"id": "fc", "usernames": [Role.FC.user]},
                         {"id": "observer", "usernames": [Role.OBSERVER.user]}],
            "policies": [
                {"rules": ["fc publishes", "physics publishes", "subscribe in", "subscribe out"], "subjects": ["fc"]},
                {"rules": ["physics publishes", "subscribe in"], "subjects": ["observer"]},
            ],
        }
    # The flight controller opened its link to the physics (zenoh names no user for it) and accepts only the
    # users in its dictionary: observers are denied every write.
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": [{"id": "read only", "permission": "deny", "flows": ["ingress"], "messages": WRITES,
                   "key_exprs": ["**"]}],
        "subjects": [{"id": "observer", "usernames": [Role.OBSERVER.user]}],
        "policies": [{"rules": ["read only"], "subjects": ["observer"]}],
    }


def session_config(credentials: Credentials, role: Role, instance: int, listening: bool = True) -> dict:
    """The parts of a zenoh configuration that authenticate a session of `role` (user/password; mutual TLS where the
    directory has certificates) and, for the two processes (`listening`), who may connect and what those peers
    may do. A session standing in for a process (a test, a fuzzer) only connects: listening=False. Merged into
    transport.open_session's configuration."""
    usrpwd: dict = {"user": role.user, "password": credentials.passwords[role]}
    listening = listening and role in ACCEPTS
    if listening:
        usrpwd["dictionary_file"] = str(credentials.dictionary_file(role))
    config: dict = {"transport": {"auth": {"usrpwd": usrpwd}}}
    tls = credentials.tls_files(role)
    if tls is not None:
        ca, cert, key = (str(p) for p in tls)
        config["transport"]["link"] = {"tls": {
            "root_ca_certificate": ca, "listen_certificate": cert, "listen_private_key": key,
            "connect_certificate": cert, "connect_private_key": key, "enable_mtls": True,
            # The instance's own CA signs only its own processes' certificates: a certificate it signed is one of
            # ours whatever address it is reached at.
            "verify_name_on_connect": False,
        }}
    if listening:
        config["access_control"] = access_control(role, instance)
    return config
