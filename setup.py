"""Declares the optional C extensions; all metadata is in pyproject.toml.

``follow_env.geometry_native`` (the geometry kernels) and ``follow_env.world.physics_native``
(the period loop of the world), which share the buffer helpers of
``follow_env/native_buffers.h``. Both are optional: without a working C compiler the install
still succeeds, ``follow_env.geometry`` uses its numpy implementation and ``follow_env.world``
its Python loop (``follow_env.geometry.NATIVE`` and ``follow_env.world.physics.NATIVE`` are
False).
"""

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

BUFFERS = "follow_env/native_buffers.h"  # buffer helpers both extensions include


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


setup(
    ext_modules=[
        Extension("follow_env.geometry_native", ["follow_env/geometry_native.c"],
                  depends=[BUFFERS], optional=True, extra_compile_args=["-O2"]),
        Extension("follow_env.world.physics_native", ["follow_env/world/physics_native.c"],
                  depends=[BUFFERS], optional=True, extra_compile_args=["-O2"]),
    ],
    cmdclass={"build_ext": BuildExt},
)
