"""Declares the optional C extension ``follow_env._geometry``; all metadata is in pyproject.toml.

The extension is optional: without a working C compiler the install still succeeds and
``follow_env.geometry`` uses its numpy implementation (``follow_env.geometry.NATIVE`` is False).
"""

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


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
    ext_modules=[Extension("follow_env._geometry", ["follow_env/_geometry.c"], optional=True,
                           extra_compile_args=["-O2"])],
    cmdclass={"build_ext": BuildExt},
)
