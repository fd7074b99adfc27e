"""``follow-train``: learn gain scheduling with stable-baselines3 (the package's modules)."""

from tuning.train.run import *  # noqa: F403
from tuning.train.run import main

__all__ = ["main"]
