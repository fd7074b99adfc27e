"""The compiled period loop of :func:`~follow_env.world.world.step_worlds` (optional).

The physics steps of one control period (walkers aimed at their key points, the control
body steered, the space stepped, the base's speed clamped, its path length summed) are the
Python loop ``World._advance``, the reference. The extension ``follow_env.world.physics_native``
(``follow_env/world/physics_native.c``, built by ``setup.py`` when a C compiler is available) runs
the same arithmetic in the same order for every world of a batch in one call, calling
Chipmunk directly through the addresses of pymunk's own cffi functions, so a world's state
after a period is bit-identical whichever loop ran it (``tests/test_world_native.py``).

The same extension walks the ORCA crowds of a batch through a key interval in one call
(:func:`~follow_env.world.crowd.walk_crowd_batch`, whose loop of ``pyrvo`` calls is the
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

from follow_env.native import Switch, load_extension, native_setting

__all__ = ["CROWD_NATIVE", "NATIVE", "crowd_kernel", "enabled", "kernel", "use_native"]

_ABI = 6
"""Version of the ``advance`` call; the extension must report the same (``ABI``)."""


def _problem(extension) -> str | None:
    """Initialise the compiled loop with pymunk's Chipmunk functions; why it cannot be used
    (a stale build, a cpFloat that is not a double), or None."""
    abi = getattr(extension, "ABI", None)
    if abi != _ABI:
        return (f"follow_env.world.physics_native is stale (ABI {abi}, need {_ABI}); "
                "rebuild it with pip install -e .")
    from pymunk import cp as lib
    from pymunk import ffi

    # the C side declares cpFloat as double and cpVect as {double x, y}
    if ffi.sizeof("cpFloat") != 8 or ffi.sizeof("cpVect") != 16:
        return "follow_env.world.physics_native: pymunk's cpFloat is not a double"
    extension.init(tuple(int(ffi.cast("uintptr_t", ffi.addressof(lib, name)))
                         for name in extension.FUNCTIONS))
    return None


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


_EXTENSION = load_extension("follow_env.world.physics_native", _problem,
                            "using the Python loop")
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

_SWITCH = Switch(_EXTENSION, "follow_env.world.physics_native")  # .active: what step_worlds calls
use_native = _SWITCH.use
"""``with use_native(False):`` the Python reference inside the block (``True``: the compiled
loop; RuntimeError when it is not loaded)."""


def kernel():
    """The compiled loop in use, or None when ``step_worlds`` runs the Python reference."""
    return _SWITCH.active


def crowd_kernel():
    """The compiled loop when it walks the crowds (:data:`CROWD_NATIVE` and enabled), or
    None when :func:`~follow_env.world.crowd.walk_crowd_batch` runs the Python reference."""
    return _SWITCH.active if CROWD_NATIVE else None


def enabled() -> bool:
    """True when ``step_worlds`` runs the compiled loop."""
    return _SWITCH.active is not None
