"""Pure control laws: state inside, ``update(...) -> command``, no I/O, no clock reads.

Every law takes the measured interval ``dt_s`` of the cycle; laws that the paper writes
per sample (sums of errors) count each cycle as ``dt_s / period_s`` samples, so that at
the nominal period they are exactly the paper's discrete equations.
"""

from .adaptive import AdaptiveGuards, AdaptiveKalmanPI, RateLoopInverseModel, VoltageInverseModel
from .axis import AxisController
from .feedback_filter import FeedbackFilter
from .kalman import ConstantVelocityKalman, KalmanSettings
from .kalman_pi import KalmanPI
from .pid import PID
from .rate_loop import RatePI

__all__ = [
    "AdaptiveGuards",
    "AdaptiveKalmanPI",
    "AxisController",
    "ConstantVelocityKalman",
    "FeedbackFilter",
    "KalmanPI",
    "KalmanSettings",
    "PID",
    "RateLoopInverseModel",
    "RatePI",
    "VoltageInverseModel",
]
