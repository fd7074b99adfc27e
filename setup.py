"""Declares the optional C extensions; all metadata is in pyproject.toml.

``follow_env.geometry_native`` (the geometry kernels), ``follow_env.world.physics_native``
(the period loop of the world), ``follow_env.sensors.noise_native`` (the sensors' random
draws, linked against numpy's ``npyrandom``), ``follow_env.controller.obstacle_native``
(module 1002's obstacle reading of N robots) and ``follow_env.controller.motion_native`` (the
controller's module 1005 tick), which share the buffer helpers of
``follow_env/native_buffers.h``. All are optional: without a working C compiler the install
still succeeds, ``follow_env.geometry`` and ``follow_env.controller.obstacle`` use their numpy
implementations, ``follow_env.world`` its Python loop, the sensors draw through the Generator
methods and the controller runs its numpy module 1005 (``NATIVE`` of ``follow_env.geometry``,
``follow_env.world.physics`` and ``follow_env.controller.obstacle``, ``NOISE_NATIVE`` of
``follow_env.sensors.common``, ``MOTION_NATIVE`` of ``follow_env.controller.controller``, are
False).
"""

import os

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

BUFFERS = "follow_env/native_buffers.h"  # buffer helpers every extension includes
NUMPY_RULES = "follow_env/native_numpy.h"  # numpy's float64 rules the kernels mirror


class BuildExt(build_ext):
    """Strict IEEE flags per compiler: no fast-math and no fused multiply-add contraction."""

    def build_extensions(self) -> None:
        if self.compiler.compiler_type == "msvc":
            flags = ["/O2", "/fp:precise"]
        else:
            flags = ["-O2", "-ffp-contract=off", "-fno-fast-math"]
        for ext in self.extensions:
            ext.extra_compile_args = flags
        super().build_extensions()


def noise_extension() -> list[Extension]:
    """The random-draw kernel, built against the numpy of the build (none without numpy)."""
    try:
        import numpy
    except ImportError:
        return []
    include = numpy.get_include()
    libraries = [os.path.join(os.path.dirname(numpy.__file__), "random", "lib"),
                 os.path.join(os.path.dirname(include), "lib")]
    return [Extension("follow_env.sensors.noise_native", ["follow_env/sensors/noise_native.c"],
                      depends=[BUFFERS], optional=True, include_dirs=[include],
                      library_dirs=libraries, libraries=["npyrandom", "npymath"])]


def kernel(name: str, source: str, *headers: str) -> Extension:
    """An optional extension of one C file that includes the shared ``headers``."""
    return Extension(name, [source], depends=[BUFFERS, *headers], optional=True)


setup(
    ext_modules=[
        kernel("follow_env.geometry_native", "follow_env/geometry_native.c", NUMPY_RULES),
        kernel("follow_env.world.physics_native", "follow_env/world/physics_native.c"),
        kernel("follow_env.controller.obstacle_native",
               "follow_env/controller/obstacle_native.c", NUMPY_RULES),
        kernel("follow_env.controller.motion_native", "follow_env/controller/motion_native.c",
               NUMPY_RULES),
        *noise_extension(),
    ],
    cmdclass={"build_ext": BuildExt},
)
