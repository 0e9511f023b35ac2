"""Build of the compiled tick: one C shared library on MuJoCo's C API.

The `mujoco` wheel ships MuJoCo's headers (include/) and `libmujoco.so.<version>`, so the
library needs no CMake, Eigen or Boost: it compiles against those headers and links the
library by its SONAME, which `import mujoco` has already loaded when the engine opens it.
The extension is optional: without a C compiler the install still succeeds and
`telesar.engine` says why the compiled engine is missing.
"""

from __future__ import annotations

import glob
import os

from setuptools import Extension, setup

# Reproducible floating point: no fast-math, no fused multiply-add contraction.
CFLAGS = ["-O2", "-std=c11", "-fno-fast-math", "-ffp-contract=off", "-fPIC", "-Wall", "-Wno-unused-function"]


def _extensions() -> list[Extension]:
    import mujoco  # a build requirement (pyproject [build-system])

    root = os.path.dirname(mujoco.__file__)
    libs = sorted(glob.glob(os.path.join(root, "libmujoco.so.*")))
    if not libs:
        raise RuntimeError(f"the mujoco wheel at {root} has no libmujoco.so.*")
    here = os.path.dirname(os.path.abspath(__file__))
    sources = sorted(glob.glob(os.path.join("backend", "telesar", "engine", "csrc", "*.c")))
    return [
        Extension(
            "telesar.engine._tsengine",
            sources=sources,
            include_dirs=[os.path.join(root, "include"), os.path.join(here, "backend/telesar/engine/csrc")],
            extra_compile_args=CFLAGS,
            # Link the SONAME itself; the rpath only helps when the build's mujoco is the one
            # that runs (the engine loads it through `import mujoco` first in any case).
            extra_link_args=[f"-L{root}", f"-l:{os.path.basename(libs[-1])}", f"-Wl,-rpath,{root}"],
            optional=True,
        )
    ]


setup(ext_modules=_extensions())
