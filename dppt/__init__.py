"""dppt: Deep Predictive Policy Training (Ghadirzadeh et al., IROS 2017), reproduced in MuJoCo."""

import os
import sys
import warnings

# Rendering runs on the CPU through EGL (Mesa); mujoco reads this when it is first imported.
if "mujoco" in sys.modules and "MUJOCO_GL" not in os.environ:
    warnings.warn("mujoco was imported before dppt without MUJOCO_GL set: rendering will not use "
                  "EGL. Import dppt first or export MUJOCO_GL=egl.", stacklevel=2)
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

__version__ = "0.1.0"
