"""promp-rollout from Python: NumPy in and out.

Learn a ProMP from demonstrations, condition it on via-points, and execute its model-based
stochastic controller in batches of rollouts, with the same numbers as the command line
``promp-rollout``. Every function is a thin binding over the Rust library; bad inputs raise
:class:`PrompRolloutError` with the command line's one-line message.
"""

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
