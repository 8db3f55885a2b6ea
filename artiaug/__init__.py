"""artiaug: few-shot generation of simulator-ready articulated objects."""

import os

# Offscreen rendering (contact sheets) needs a GL backend chosen before MuJoCo is first imported;
# EGL works headless, with Mesa's software driver where there is no GPU.
os.environ.setdefault("MUJOCO_GL", "egl")

from artiaug.errors import ArtiaugError

__version__ = "0.1.0"

__all__ = ["ArtiaugError", "__version__"]
