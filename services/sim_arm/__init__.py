"""sim_arm: the MuJoCo simulation of the Panda cell."""

import os

# Headless rendering: MuJoCo picks its GL backend when first imported, so this must come first.
os.environ.setdefault("MUJOCO_GL", "egl")
