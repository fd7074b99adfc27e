"""How the optional compiled extensions of follow-env are loaded and switched.

Every extension has a Python or numpy reference that gives the same bits; the extension is
used when it is built. ``FOLLOW_ENV_NATIVE=0`` (``false``, ``no``, ``off``) in the environment
forces the references at import, ``FOLLOW_ENV_NATIVE=1`` (``true``, ``yes``, ``on``) makes a
missing, stale or failing extension an ImportError; unset or anything else: use what is built
and passes its checks (else warn and use the reference). A :class:`Switch` chooses between the
loaded extension and the reference inside a ``with`` block (tests, benchmarks).
"""

from __future__ import annotations

import importlib
import os
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import ModuleType

__all__ = ["Switch", "load_extension", "native_setting"]


def native_setting() -> bool | None:
    """``FOLLOW_ENV_NATIVE`` read now: False (references only), True (extensions required),
    None (each extension used when it is built)."""
    value = os.environ.get("FOLLOW_ENV_NATIVE", "").strip().lower()
    if value in ("0", "false", "no", "off"):
        return False
    if value in ("1", "true", "yes", "on"):
        return True
    return None


def load_extension(name: str, problem: Callable[[ModuleType], str | None],
                   reference: str) -> ModuleType | None:
    """The extension module ``name``, or None when the reference is to be used.

    Args:
        name: the module to import (``follow_env.geometry_native``, ...).
        problem: checks (and initialises) the imported module: None when it is fit to use,
            else why not (a stale build, a failed self-check).
        reference: what is used instead, for the warning (``"using numpy"``, ...).

    Raises:
        ImportError: ``FOLLOW_ENV_NATIVE=1`` and the module is missing or has a problem.
    """
    required = native_setting()
    if required is False:
        return None
    try:
        module = importlib.import_module(name)
    except ImportError:
        if required:
            raise
        return None
    message = problem(module)
    if message is None:
        return module
    if required:
        raise ImportError(message)
    warnings.warn(f"{message}; {reference}", RuntimeWarning, stacklevel=2)
    return None


class Switch:
    """The extension a module's functions call (``active``), or None for the reference.

    Args:
        extension: the loaded extension (:func:`load_extension`), or None.
        name: its module name, for the error of :meth:`use`.
    """

    def __init__(self, extension: ModuleType | None, name: str) -> None:
        self.extension = extension
        self.name = name
        self.active = extension

    @contextmanager
    def use(self, enabled: bool = True) -> Iterator[None]:
        """Call the extension (``True``) or the reference (``False``) inside the block.

        Raises:
            RuntimeError: ``enabled`` is True but the extension is not loaded.
        """
        if enabled and self.extension is None:
            raise RuntimeError(f"{self.name} is not loaded (not built, or FOLLOW_ENV_NATIVE=0)")
        previous = self.active
        self.active = self.extension if enabled else None
        try:
            yield
        finally:
            self.active = previous
