"""Session-level splits: a salted SHA-256 of the session name picks train, val or test.

Splits are assigned per *session* (a recording session or episode), never per frame, so
near-duplicate or augmented frames of one session never straddle train and validation, adding
a session never moves another, and the result does not depend on Python's ``hash()`` seed.
"""

from __future__ import annotations

import hashlib

from edgedrive.data.dataset.schema import DEFAULT_SALT


def session_unit(session: str, salt: str = DEFAULT_SALT) -> float:
    """A uniform number in [0, 1) from SHA-256 of ``salt`` and ``session`` (stable everywhere)."""
    digest = hashlib.sha256(f"{salt}\x00{session}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


def split_for_session(
    session: str,
    val_fraction: float = 0.1,
    test_fraction: float = 0.0,
    salt: str = DEFAULT_SALT,
) -> str:
    """The split ('train', 'val' or 'test') of a whole session; depends only on its name and salt.

    About ``val_fraction`` / ``test_fraction`` of sessions (not of frames) go to val / test.
    """
    _check_fractions(val_fraction, test_fraction)
    u = session_unit(session, salt)
    if u < test_fraction:
        return "test"
    if u < test_fraction + val_fraction:
        return "val"
    return "train"


def _check_fractions(val_fraction: float, test_fraction: float) -> None:
    if not (0.0 <= val_fraction <= 1.0 and 0.0 <= test_fraction <= 1.0):
        raise ValueError(
            f"val_fraction and test_fraction must be in [0, 1] (got {val_fraction}, {test_fraction})"
        )
    if val_fraction + test_fraction > 1.0:
        raise ValueError(
            f"val_fraction + test_fraction must be <= 1 (got {val_fraction + test_fraction})"
        )
