"""dppt: Deep Predictive Policy Training (Ghadirzadeh et al., IROS 2017), reproduced in MuJoCo."""

import os

# Rendering runs on the CPU through EGL (Mesa); this must be set before mujoco is imported.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

__version__ = "0.1.0"
