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

# Denormal floats are flushed to zero for the whole process, before any thread pool exists
# (OpenMP, MuJoCo and renderer threads inherit the setting when they are created; set later, it
# would reach this thread only). The spatial soft-argmax at temperature 0.05 drives most softmax
# weights of a response map into the denormal range, which x86 computes in microcode:
# perception training ran at 200 instead of 456 images/s on the paper dataset, with identical
# losses, and the tiny-profile tables came out byte-identical (docs/design.md §10).
import torch as _torch  # noqa: E402

_torch.set_flush_denormal(True)

__version__ = "0.1.0"
