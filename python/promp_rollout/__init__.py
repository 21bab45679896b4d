"""promp-rollout from Python: NumPy in and out.

Learn a ProMP from demonstrations, condition it on via-points, and execute its model-based
stochastic controller in batches of rollouts, with the same numbers as the command line
``promp-rollout``. Every function is a thin binding over the Rust library; bad inputs raise
:class:`PrompRolloutError` with the command line's one-line message.
"""

import os as _os

# The CLI's quiet Vulkan probe (src/engine/gpu/device.rs, quiet_display_probe): without a
# Wayland session (no XDG_RUNTIME_DIR) Mesa's device-select layer can only fail to connect,
# loudly, twice per GPU run; its documented switch turns the probe off. A device choice the
# user made (NODEVICE_SELECT, MESA_VK_DEVICE_SELECT) is left alone.
if not any(_os.environ.get(k) for k in ("XDG_RUNTIME_DIR", "NODEVICE_SELECT", "MESA_VK_DEVICE_SELECT")):
    _os.environ["NODEVICE_SELECT"] = "1"

from ._native import Demos, ProMP, PrompRolloutError, Result, __version__, batch_eval, demos, fit, simulate
from ._reproduce import reproduce
from ._sweep import sweep

__all__ = [
    "Demos",
    "ProMP",
    "PrompRolloutError",
    "Result",
    "__version__",
    "batch_eval",
    "demos",
    "fit",
    "reproduce",
    "simulate",
    "sweep",
]
