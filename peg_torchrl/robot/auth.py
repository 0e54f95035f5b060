"""The link's optional pre-shared key: every command carries a truncated HMAC-SHA256.

For links that cross a shared network (``docs/protocol.md``, "Authentication"): the PC and
the controller hold the same secret key; an authenticated COMMAND is 148 bytes, its first
128 bytes as an unauthenticated one, then :data:`TAG_SIZE` bytes of

    HMAC-SHA256(key, session (u32, little-endian) || bytes 0..127)[:16]

and the CRC of bytes 0..143. ``session`` is the number the controller picked when it
accepted the START_LINK (sent in every STATE), 0 for the START_LINK itself: a command
recorded in one session is worthless in the next, and within a session the sequence rule
drops a replay.

A key file holds the key as hexadecimal text (32 to 128 digits, 16 to 64 bytes); on POSIX
it must not be readable by group or others (``chmod 600``), as ssh asks of a private key.
Make one with ``(umask 077; python -c "import secrets; print(secrets.token_hex(32))" > link.key)``.

Standard library only.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import struct

#: Bytes of the HMAC-SHA256 kept in a command (128 bits).
TAG_SIZE = 16
#: Bytes of a command the tag covers (the header and the body, everything before the tag).
SIGNED_SIZE = 128
KEY_MIN_BYTES, KEY_MAX_BYTES = 16, 64
_SESSION = struct.Struct("<I")


def command_tag(key: bytes, session: int, signed: bytes) -> bytes:
    """The :data:`TAG_SIZE`-byte tag of the first :data:`SIGNED_SIZE` bytes ``signed`` of a
    command sent in ``session`` (0 for START_LINK)."""
    return hmac.new(key, _SESSION.pack(session) + signed, hashlib.sha256).digest()[:TAG_SIZE]


def tag_valid(key: bytes, session: int, data: bytes) -> bool:
    """Whether the 148-byte authenticated command ``data`` carries the right tag for ``session``
    (compared in constant time)."""
    if len(data) < SIGNED_SIZE + TAG_SIZE:
        return False
    expected = command_tag(key, session, data[:SIGNED_SIZE])
    return hmac.compare_digest(expected, data[SIGNED_SIZE:SIGNED_SIZE + TAG_SIZE])


def parse_key(text: str, name: str = "auth_key_file") -> bytes:
    """The key in ``text`` (hexadecimal, surrounding white space ignored)."""
    digits = "".join(text.split())
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        raise ValueError(f"{name}: the key is invalid: expected hexadecimal digits only "
                         f"(got {len(digits)} characters that are not)") from None
    if not KEY_MIN_BYTES <= len(key) <= KEY_MAX_BYTES:
        raise ValueError(f"{name}: a key of {len(key)} bytes is invalid: expected {KEY_MIN_BYTES} to "
                         f"{KEY_MAX_BYTES} bytes ({2 * KEY_MIN_BYTES} to {2 * KEY_MAX_BYTES} hex digits)")
    return key


def load_key(path: str, name: str = "auth_key_file") -> bytes:
    """The key in the file ``path``; refused when the file is readable by group or others."""
    try:
        st = os.stat(path)
    except OSError as e:
        raise ValueError(f"{name}={path!r} is invalid: cannot read the key file ({e.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{name}={path!r} is invalid: expected a regular file holding the key")
    if os.name == "posix" and st.st_mode & 0o077:
        raise ValueError(f"{name}={path!r} is invalid: the key file is open to group or others (mode "
                         f"{stat.S_IMODE(st.st_mode):04o}); make it private with chmod 600")
    if st.st_size > 4096:
        raise ValueError(f"{name}={path!r} is invalid: {st.st_size} bytes is too large for a key file "
                         "(expected one line of hexadecimal digits)")
    with open(path, encoding="ascii", errors="replace") as f:
        return parse_key(f.read(), name=f"{name}={path!r}")
