"""How the optional compiled extensions of follow-env are chosen (``FOLLOW_ENV_NATIVE``).

Every extension has a Python or numpy reference that gives the same bits; the extension is
used when it is built. ``FOLLOW_ENV_NATIVE=0`` (``false``, ``no``, ``off``) in the environment
forces the references at import, ``FOLLOW_ENV_NATIVE=1`` (``true``, ``yes``, ``on``) makes a
missing or stale extension an ImportError; unset or anything else: use what is built.
"""

from __future__ import annotations

import os

__all__ = ["native_setting"]


def native_setting() -> bool | None:
    """``FOLLOW_ENV_NATIVE`` read now: False (references only), True (extensions required),
    None (each extension used when it is built)."""
    value = os.environ.get("FOLLOW_ENV_NATIVE", "").strip().lower()
    if value in ("0", "false", "no", "off"):
        return False
    if value in ("1", "true", "yes", "on"):
        return True
    return None
