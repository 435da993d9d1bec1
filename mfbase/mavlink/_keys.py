"""Reading a MAVLink 2 signing key file (``--signing-key``) in the forms MAVProxy users have."""

from __future__ import annotations

import hashlib
from pathlib import Path

from mfbase.errors import MfswarmError

#: The forms of a signing key file, as :func:`read_signing_key` names them.
KEY_FORMS = ("32 raw bytes", "64 hex digits", "passphrase")
_KEY_HINT = ("give a file with exactly 32 raw bytes, 64 hex digits, or a text passphrase "
             "(key = SHA-256 of the stripped text, as MAVProxy's 'signing setup')")


def read_signing_key(path: str | Path) -> tuple[bytes, str]:
    """Read a MAVLink 2 signing key and say which form the file held.

    The file holds exactly 32 raw bytes, or 64 hexadecimal characters (surrounding whitespace
    allowed), or a passphrase: UTF-8 text without control characters, key = SHA-256 of the
    stripped text (as MAVProxy's ``signing setup``). Anything else is refused rather than
    guessed: binary data of another length (a truncated or padded key would silently become
    a different key) and hex-digit text of the wrong length (a mistyped key).

    Returns:
        ``(key: 32 bytes, form: one of KEY_FORMS)``.
    Raises:
        MfswarmError: unreadable, empty or ambiguous file.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise MfswarmError(f"--signing-key: cannot read {p}: {exc.strerror}; {_KEY_HINT}"
                           ) from exc
    if len(raw) == 32:
        return raw, KEY_FORMS[0]
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        text = None
    if text is None or any(ord(c) < 32 or ord(c) == 127 for c in text if c not in "\t\n\r"):
        raise MfswarmError(f"--signing-key: {p} holds {len(raw)} bytes of binary data, not a "
                           f"key (a truncated or padded raw key?); {_KEY_HINT}")
    if not text:
        raise MfswarmError(f"--signing-key: {p} is empty; {_KEY_HINT}")
    if all(c in "0123456789abcdefABCDEF" for c in text):
        if len(text) == 64:
            return bytes.fromhex(text), KEY_FORMS[1]
        if len(text) >= 32:
            raise MfswarmError(f"--signing-key: {p} holds {len(text)} hex digits; a hex key "
                               f"has exactly 64; {_KEY_HINT}")
    return hashlib.sha256(text.encode()).digest(), KEY_FORMS[2]


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte key of :func:`read_signing_key` (without the form)."""
    return read_signing_key(path)[0]
