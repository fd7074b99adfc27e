"""How the optional compiled extensions of follow-env are loaded and switched.

Every extension has a Python or numpy reference that gives the same bits; the extension is
used when it is built. ``FOLLOW_ENV_NATIVE=0`` (``false``, ``no``, ``off``) in the environment
forces the references at import, ``FOLLOW_ENV_NATIVE=1`` (``true``, ``yes``, ``on``) makes a
missing, stale or failing extension an ImportError; unset or anything else: use what is built
and passes its checks (else warn and use the reference). A :class:`Switch` chooses between the
loaded extension and the reference inside a ``with`` block (tests, benchmarks).

A kernel that calls the C library's ``cos``, ``sin`` or ``atan2`` gives numpy's bits only
where numpy's float64 loops give the C library's: numpy has SIMD builds of some of them for
some CPUs (``arctan2`` on AVX-512, for one). Such a kernel checks the platform with
:func:`libm_differs` and answers :class:`Unsupported` when they differ: it is then not used,
with a warning, even under ``FOLLOW_ENV_NATIVE=1`` (the build is fine; this CPU's numpy is
another reference).
"""

from __future__ import annotations

import importlib
import os
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import ModuleType

__all__ = ["Switch", "Unsupported", "libm_differs", "load_extension", "native_setting",
           "same_numbers"]


class Unsupported(str):
    """An answer of a ``problem`` check (:func:`load_extension`) that belongs to this machine,
    not to the build (see :func:`libm_differs`): the reference is used, with a warning, even
    when ``FOLLOW_ENV_NATIVE=1`` requires the extensions."""


def libm_differs(functions: tuple[str, ...] = ("cos", "sin", "arctan2"),
                 n: int = 2048) -> str | None:
    """The first of numpy's float64 ``functions`` (``cos``, ``sin``, ``arctan2``) whose
    values differ from the C library's (``math.cos``, ``math.sin``, ``math.atan2``) on ``n``
    finite, non-zero arguments drawn once with a fixed seed, or None when all agree."""
    import math

    import numpy as np

    rng = np.random.default_rng(20261222)
    x = rng.uniform(-8.0, 8.0, n)
    y = rng.uniform(-8.0, 8.0, n)
    libm = {"cos": math.cos, "sin": math.sin, "arctan2": math.atan2}
    for name in functions:
        if name == "arctan2":
            numpy_values = np.arctan2(y, x).tolist()
            c_values = [libm[name](b, a) for a, b in zip(x.tolist(), y.tolist())]
        else:
            numpy_values = getattr(np, name)(x).tolist()
            c_values = [libm[name](a) for a in x.tolist()]
        if numpy_values != c_values:
            return name
    return None


def same_numbers(a: object, b: object) -> bool:
    """The same dtype, shape and values, nans at the same places and the same signs of zero:
    what a kernel's self-check at import asks of its answers against the reference. (Not a
    nan's own bits: where two nans meet, numpy's loops give either one's, depending on the
    batch size and the place in it.)"""
    import numpy as np

    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
        return False
    x, y = a.astype(float), b.astype(float)
    return np.array_equal(np.signbit(x) & ~np.isnan(x), np.signbit(y) & ~np.isnan(y))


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
            else why not (a stale build, a failed self-check; an :class:`Unsupported` answer:
            this machine's numpy is not what the kernel reproduces).
        reference: what is used instead, for the warning (``"using numpy"``, ...).

    Raises:
        ImportError: ``FOLLOW_ENV_NATIVE=1`` and the module is missing or has a problem
            other than an :class:`Unsupported` one.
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
    if required and not isinstance(message, Unsupported):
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
