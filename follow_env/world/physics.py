"""The compiled period loop of :func:`~follow_env.world.world.step_worlds` (optional).

The physics steps of one control period (walkers aimed at their key points, the control
body steered, the space stepped, the base's speed clamped, its path length summed) are the
Python loop ``World._advance``, the reference. The extension ``follow_env.world.physics_native``
(``follow_env/world/physics_native.c``, built by ``setup.py`` when a C compiler is available) runs
the same arithmetic in the same order for every world of a batch in one call, calling
Chipmunk directly through the addresses of pymunk's own cffi functions, so a world's state
after a period is bit-identical whichever loop ran it (``tests/test_world_native.py``).

The same extension walks the ORCA crowds of a batch through a key interval in one call
(:func:`~follow_env.world.crowd.walk_crowds`, whose loop of ``pyrvo`` calls is the
reference), calling RVO2 directly: the functions of the RVO2 library that pyrvo itself loads
(``libRVO`` beside pyrvo's extension), on the simulators that the pyrvo objects hold, so the
walk is bit-identical too (``tests/test_crowd.py``). At import the compiled path reads agent
positions back against pyrvo's own answer; if the library is not found or the check fails,
the crowds walk in Python (:func:`crowd_kernel` is None) and the physics stays compiled.

``step_worlds`` uses the compiled loop when it is loaded (:data:`NATIVE`) and enabled.
``FOLLOW_ENV_NATIVE=0`` in the environment forces the reference at import (as for
``follow_env.geometry``), ``FOLLOW_ENV_NATIVE=1`` makes a missing or stale extension an
ImportError; :func:`use_native` switches inside a block (tests and benchmarks).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from contextlib import contextmanager

from follow_env.native import native_setting

__all__ = ["CROWD_NATIVE", "NATIVE", "crowd_kernel", "enabled", "kernel", "use_native"]

_ABI = 4
"""Version of the ``advance`` call; the extension must report the same (``ABI``)."""


def _load_extension():
    """The compiled loop, initialised with pymunk's Chipmunk functions, or None (not built,
    stale, or ``FOLLOW_ENV_NATIVE=0``)."""
    required = native_setting()
    if required is False:
        return None
    try:
        from follow_env.world import physics_native
    except ImportError:
        if required:
            raise
        return None
    message = None
    if getattr(physics_native, "ABI", None) != _ABI:
        abi = getattr(physics_native, "ABI", None)
        message = (f"follow_env.world.physics_native is stale (ABI {abi}, need {_ABI}); "
                   "rebuild it with pip install -e .")
    else:
        from pymunk import cp as lib
        from pymunk import ffi

        # the C side declares cpFloat as double and cpVect as {double x, y}
        if ffi.sizeof("cpFloat") != 8 or ffi.sizeof("cpVect") != 16:
            message = "follow_env.world.physics_native: pymunk's cpFloat is not a double"
        else:
            physics_native.init(tuple(int(ffi.cast("uintptr_t", ffi.addressof(lib, name)))
                                for name in physics_native.FUNCTIONS))
    if message is not None:
        if required:
            raise ImportError(message)
        warnings.warn(message + "; using the Python loop", RuntimeWarning, stacklevel=2)
        return None
    return physics_native


def _bind_crowd(extension) -> str | None:
    """Hand the RVO2 functions of pyrvo's library to ``extension``'s crowd walk and check
    that it reads a simulator as pyrvo does; None on success, else why not."""
    import ctypes
    from pathlib import Path

    import pyrvo

    libraries = sorted(Path(pyrvo.__file__).parent.glob(".libs/libRVO.so*"))
    if not libraries:
        return "pyrvo's RVO2 library (pyrvo/.libs/libRVO.so*) was not found"
    try:
        library = ctypes.CDLL(str(libraries[0]))
        addresses = [ctypes.cast(getattr(library, name), ctypes.c_void_p).value
                     for name in extension.RVO_FUNCTIONS]
    except (OSError, AttributeError) as error:
        return f"pyrvo's RVO2 library lacks a function the crowd walk calls ({error})"
    extension.init_crowd(pyrvo.RVOSimulator, addresses)
    sim = pyrvo.RVOSimulator()
    sim.set_agent_defaults(1.0, 4, 1.0, 1.0, 0.3, 1.0, (0.0, 0.0))
    points = [(1.25, -2.5), (3.5, 4.75), (-0.125, 7.0)]
    agents = [sim.add_agent(point) for point in points]
    if [extension.agent_position(sim, a) for a in agents] != points:
        return "the compiled crowd walk reads pyrvo's simulators wrongly"
    return None


_EXTENSION = _load_extension()
NATIVE: bool = _EXTENSION is not None
"""True when the compiled loop ``follow_env.world.physics_native`` loaded (and is used by
default)."""

_CROWD_PROBLEM = None if _EXTENSION is None else _bind_crowd(_EXTENSION)
if _CROWD_PROBLEM is not None:
    if native_setting():
        raise ImportError(_CROWD_PROBLEM)
    warnings.warn(_CROWD_PROBLEM + "; the crowds walk in Python", RuntimeWarning, stacklevel=1)
CROWD_NATIVE: bool = _EXTENSION is not None and _CROWD_PROBLEM is None
"""True when the compiled loop also walks the ORCA crowds (and does by default)."""

_kernel = _EXTENSION  # what step_worlds calls; None: the Python reference


def kernel():
    """The compiled loop in use, or None when ``step_worlds`` runs the Python reference."""
    return _kernel


def crowd_kernel():
    """The compiled loop when it walks the crowds (:data:`CROWD_NATIVE` and enabled), or
    None when :func:`~follow_env.world.crowd.walk_crowds` runs the Python reference."""
    return _kernel if CROWD_NATIVE else None


def enabled() -> bool:
    """True when ``step_worlds`` runs the compiled loop."""
    return _kernel is not None


@contextmanager
def use_native(enabled: bool = True) -> Iterator[None]:
    """Run the compiled loop (``True``) or the Python reference (``False``) inside the block.

    Raises:
        RuntimeError: ``enabled`` is True but the extension is not loaded (:data:`NATIVE`).
    """
    global _kernel
    if enabled and _EXTENSION is None:
        raise RuntimeError("follow_env.world.physics_native is not loaded (not built, or "
                           "FOLLOW_ENV_NATIVE=0)")
    previous = _kernel
    _kernel = _EXTENSION if enabled else None
    try:
        yield
    finally:
        _kernel = previous
