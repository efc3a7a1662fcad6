"""The compiled hot paths (swarm/_kernels.c: eq. 4's window sum and the logistic of a window).

Everything else about the package is in pyproject.toml; an extension module still needs this file, as
setuptools' ``[tool.setuptools.ext-modules]`` table is experimental. The extension is optional: without a C
compiler the install succeeds and swarm runs on its NumPy path (``swarm.kernels.COMPILED`` says which).
"""

import sys

from setuptools import Extension, setup

# -ffp-contract=off: no fused multiply-adds, so every machine rounds as the baseline build does.
GCC_LIKE = ["-O3", "-ffp-contract=off", "-Wno-psabi"]

setup(
    ext_modules=[
        Extension(
            "swarm._kernels",
            sources=["swarm/_kernels.c"],
            extra_compile_args=[] if sys.platform == "win32" else GCC_LIKE,
            optional=True,
        )
    ]
)
