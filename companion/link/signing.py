"""MAVLink 2 signing helpers shared by the companion and the bundled SITL: the 32-byte key file
and the signing timestamp (10 us units since 2015-01-01, docs/design/mavlink.md signing section)."""

from __future__ import annotations

import time
from pathlib import Path

SIGNING_EPOCH_S = 1420070400  # 2015-01-01T00:00:00Z, the MAVLink signing epoch


def load_signing_key(path: str | Path) -> bytes:
    """A 32-byte signing key file: raw bytes or 64 hex characters."""
    data = Path(path).read_bytes()
    if len(data) == 32:
        return data
    try:
        key = bytes.fromhex(data.strip().decode())
    except (UnicodeDecodeError, ValueError):
        raise ValueError(f"{path}: a signing key is 32 raw bytes or 64 hex characters") from None
    if len(key) != 32:
        raise ValueError(f"{path}: a signing key is 32 bytes, this one has {len(key)}")
    return key


def signing_timestamp_now() -> int:
    """The current signing timestamp [10 us since the signing epoch]."""
    return int((time.time() - SIGNING_EPOCH_S) * 100_000)
