"""MAVLink 2 message signing, PX4-compatible and strict.

A signed MAVLink 2 frame ends in 13 bytes: link id (u8), timestamp (u48, units of 10 us since 2015-01-01 00:00
UTC) and the first 6 bytes of SHA-256(secret key + the frame up to and including the timestamp). The vehicle:

- keeps one 32-byte secret key (SETUP_SIGNING sets it, `--signing-key FILE` presets it) and the newest timestamp
  it has used or accepted, both persisted in a user-only file beside the parameter file (KeyStore);
- signs every frame it sends while it has a key;
- with MAV_SIGN_CFG = 1 (as PX4's "signing on"; 0 = off) accepts a frame only if it is signed with the key and
  its timestamp is newer than the last one accepted from that stream (link id, system, component) and, for a new
  stream, no more than REPLAY_WINDOW_S older than the newest timestamp; unsigned, wrong-key, replayed and stale
  frames are dropped and counted (Verdict). Unlike PX4, which accepts everything while signing is on but no key
  is set, such a vehicle refuses everything except SETUP_SIGNING.
- SETUP_SIGNING is accepted unsigned only while no key is set (trust on first use, as PX4), afterwards only when
  signed with the current key; an all-zero key removes the key.

The signature is checked before the timestamp is recorded, so a forged frame cannot move a stream's timestamp
ahead and lock its owner out.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import json
import os
import time
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

SIGNATURE_LEN = 13
KEY_LEN = 32
EPOCH_2015 = 1420070400.0  # 2015-01-01 00:00:00 UTC in Unix seconds
TICKS_PER_S = 100_000  # the timestamp's 10 us units
REPLAY_WINDOW_S = 60.0  # a new stream's first timestamp may be this much older than the newest (MAVLink's rule)
SETUP_SIGNING_ID = 256
V2_MAGIC, V1_MAGIC = 0xFD, 0xFE
IFLAG_SIGNED = 0x01
KEY_FILE = "signing.json"
FORMAT = "fcsim-signing"
PERSIST_EVERY_S = 10.0  # wall s between saves of the newest timestamp


class Verdict(Enum):
    ACCEPTED = "accepted"
    UNSIGNED = "unsigned"  # no signature (or MAVLink 1) while signing is on
    BAD_SIGNATURE = "bad_signature"  # signed with another key, or altered
    REPLAYED = "replayed"  # a timestamp not newer than the stream's last
    STALE = "stale"  # a new stream's timestamp too far behind the newest
    NO_KEY = "no_key"  # signing on but no key set yet: only SETUP_SIGNING gets in


def now_ticks() -> int:
    """The wall clock as a signing timestamp (10 us units since 2015-01-01 UTC)."""
    return int((time.time() - EPOCH_2015) * TICKS_PER_S)


def key_from_text(text: str) -> bytes:
    """A key file's content: 64 hex digits (the 32 bytes), or a passphrase whose SHA-256 is the key (as MAVProxy's
    `signing setup PASSPHRASE`)."""
    text = text.strip()
    if len(text) == 2 * KEY_LEN:
        with contextlib.suppress(ValueError):
            return bytes.fromhex(text)
    if not text:
        raise ValueError("the signing key file is empty")
    return hashlib.sha256(text.encode()).digest()


def read_key_file(path: Path) -> bytes:
    """The key in a user-only file (ValueError with the reason otherwise: missing, readable by others, empty)."""
    try:
        info = path.stat()
        if info.st_mode & 0o077:
            raise ValueError(f"{path} is readable by others (mode {info.st_mode & 0o777:o}): chmod 600 it")
        return key_from_text(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read the signing key {path}: {exc.strerror}") from None


def signature(key: bytes, frame_without_signature: bytes) -> bytes:
    return hashlib.sha256(key + frame_without_signature).digest()[:6]


def _message_id(frame: bytes) -> int:
    return frame[7] | frame[8] << 8 | frame[9] << 16 if frame[0] == V2_MAGIC else frame[5]


def is_signed(frame: bytes) -> bool:
    return frame[0] == V2_MAGIC and bool(frame[2] & IFLAG_SIGNED)


@dataclass
class Signing:
    """The vehicle's signing state, shared by its links (one thread: the endpoint's)."""

    key: bytes | None = None
    enabled: bool = False  # MAV_SIGN_CFG = 1
    timestamp: int = 0  # newest timestamp used or accepted
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)  # (link id, sysid, compid) -> last

    def admit(self, frame: bytes) -> Verdict:
        """Whether one whole frame may be parsed (see the module docstring)."""
        if not self.enabled:
            if self.key is not None and is_signed(frame):
                return self._verify(frame)  # a signed frame is checked even when unsigned ones are allowed
            return Verdict.ACCEPTED
        if self.key is None:
            return Verdict.ACCEPTED if _message_id(frame) == SETUP_SIGNING_ID else Verdict.NO_KEY
        if not is_signed(frame):
            return Verdict.UNSIGNED
        return self._verify(frame)

    def _verify(self, frame: bytes) -> Verdict:
        assert self.key is not None
        body, tail = frame[:-6], frame[-6:]
        if not hmac.compare_digest(signature(self.key, body), tail):
            return Verdict.BAD_SIGNATURE
        link_id = frame[-SIGNATURE_LEN]
        stamp = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, frame[5], frame[6])
        last = self.streams.get(stream)
        if last is not None and stamp <= last:
            return Verdict.REPLAYED
        if last is None and stamp + REPLAY_WINDOW_S * TICKS_PER_S < self.timestamp:
            return Verdict.STALE
        if stream not in self.streams and len(self.streams) >= MAX_STREAMS:
            self.streams.pop(next(iter(self.streams)))
        self.streams[stream] = stamp
        self.timestamp = max(self.timestamp, stamp)
        return Verdict.ACCEPTED

    def next_timestamp(self) -> int:
        """The timestamp for the next frame sent: after every one used or accepted, never behind the clock."""
        self.timestamp = max(self.timestamp + 1, now_ticks())
        return self.timestamp

    def set_key(self, key: bytes | None, timestamp: int = 0) -> None:
        self.key = key
        self.streams.clear()
        self.timestamp = max(self.timestamp, timestamp)


MAX_STREAMS = 256  # streams whose last timestamp is kept (the oldest is forgotten first)


class KeyStore:
    """The key and the newest timestamp on disk: `signing.json` beside the parameter file, mode 0600
    {"format": "fcsim-signing", "version": 1, "key": hex or null, "timestamp": int}."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._saved_at = 0.0

    def load(self) -> tuple[bytes | None, int, list[str]]:
        """(key, timestamp, warnings); a missing file is no key."""
        if self.path is None or not self.path.exists():
            return None, 0, []
        try:
            doc = json.loads(self.path.read_text())
            key = bytes.fromhex(doc["key"]) if doc.get("key") else None
            if doc.get("format") != FORMAT or (key is not None and len(key) != KEY_LEN):
                raise ValueError("not an fcsim signing file")
            return key, int(doc.get("timestamp", 0)), []
        except (OSError, ValueError, KeyError, TypeError) as exc:
            return None, 0, [f"signing file {self.path} unreadable ({exc}); no key"]

    def save(self, signing: Signing, force: bool = True) -> None:
        """Write the key and timestamp (at most every PERSIST_EVERY_S unless forced). Raises OSError."""
        now = time.monotonic()
        if self.path is None or (not force and now - self._saved_at < PERSIST_EVERY_S):
            return
        self._saved_at = now
        doc = {"format": FORMAT, "version": 1, "key": signing.key.hex() if signing.key else None,
               "timestamp": signing.timestamp}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            json.dump(doc, f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o600)
        os.replace(tmp, self.path)
