"""telesar: digital twin and teleoperation console of the TELESAR II master-slave arm."""

import os as _os
import sys as _sys

__version__ = "0.1.0"

# Importing mujoco loads a default on-screen GL backend (GLFW) unless MUJOCO_GL says
# otherwise, and loading GLFW costs ~0.3 s and a child Python process (pyGLFW's library
# version check) in every telesar process. telesar never uses that context (its eye
# renderer makes an EGL or OSMesa one itself: telesar.sim.eyes), so mujoco is imported here
# with that import switched off, and MUJOCO_GL is left as the user set it. (`mujoco.GLContext`
# is then not defined; `mujoco.egl` / `mujoco.osmesa` are.)
if "MUJOCO_GL" not in _os.environ and "mujoco" not in _sys.modules:
    _os.environ["MUJOCO_GL"] = "disable"
    try:
        import mujoco as _mujoco  # noqa: F401
    finally:
        del _os.environ["MUJOCO_GL"]
