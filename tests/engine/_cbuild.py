"""Compile C sources of the engine into a throw-away shared library for tests (no conftest).

`build_library(sources, out_dir)` runs the system C compiler with the engine's reproducible
flags (no fast-math, no FP contraction) and returns the loaded `ctypes.CDLL`;
`compiler()` is None when there is no compiler, so tests can skip with a reason.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sysconfig
from collections.abc import Sequence
from pathlib import Path

#: The engine's source folder.
CSRC = Path(__file__).resolve().parents[2] / "backend" / "telesar" / "engine" / "csrc"

#: Flags that keep results reproducible: IEEE double arithmetic in source order.
FLAGS = ("-O2", "-fPIC", "-shared", "-std=c11", "-fno-fast-math", "-ffp-contract=off")


def compiler() -> str | None:
    """The C compiler to use: $CC, else `cc`, else the one Python was built with; None if absent."""
    for name in (os.environ.get("CC"), "cc", (sysconfig.get_config_var("CC") or "").split(" ")[0]):
        if name and (path := shutil.which(name)):
            return path
    return None


def mujoco_include() -> Path:
    """The MuJoCo headers shipped in the `mujoco` wheel."""
    import mujoco

    return Path(mujoco.__file__).parent / "include"


def build_library(
    sources: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    name: str = "ts_test",
    include_dirs: Sequence[str | os.PathLike[str]] = (),
    extra_flags: Sequence[str] = (),
) -> ctypes.CDLL:
    """Compile `sources` (paths, or names relative to the engine's csrc) into
    `out_dir/lib<name>.so` and load it. Raises RuntimeError with the compiler's output on
    failure, FileNotFoundError if there is no compiler."""
    cc = compiler()
    if cc is None:
        raise FileNotFoundError("no C compiler found (tried $CC, cc and Python's CC)")
    paths = [Path(s) if Path(s).is_absolute() else CSRC / s for s in sources]
    out = Path(out_dir) / f"lib{name}.so"
    cmd = [cc, *FLAGS, *extra_flags, f"-I{CSRC}", *(f"-I{d}" for d in include_dirs)]
    cmd += [*map(str, paths), "-o", str(out), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"compiling {[p.name for p in paths]} failed:\n{done.stderr}")
    return ctypes.CDLL(str(out))
