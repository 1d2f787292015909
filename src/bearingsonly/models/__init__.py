"""Target, observer and measurement models (paper eqs. (1), (2), (27))."""

from bearingsonly.models.measurement import BearingSensor
from bearingsonly.models.observer import observer_leg, observer_step
from bearingsonly.models.target import ConstantVelocity, MotionModel, StaticTarget

__all__ = [
    "BearingSensor",
    "ConstantVelocity",
    "MotionModel",
    "StaticTarget",
    "observer_leg",
    "observer_step",
]
