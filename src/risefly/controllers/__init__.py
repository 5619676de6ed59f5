"""Controllers: one module per controller, all sharing the protocol of :mod:`.base`."""

from __future__ import annotations

from risefly.controllers import registry
from risefly.controllers.adaptive import RobustAdaptiveController
from risefly.controllers.base import Controller
from risefly.controllers.lqr import LQRController
from risefly.controllers.mackunis import MacKunis2009Controller
from risefly.controllers.neural import NeuralRobustController
from risefly.controllers.optimal import RobustOptimalController
from risefly.controllers.pid import PIDController
from risefly.controllers.robust import RobustController
from risefly.controllers.selftuning import SelfTuningRobustController

#: Controllers by CLI name (the registry, filled as each class is defined; ordered by kind).
CONTROLLERS: dict[str, type[Controller]] = registry.CONTROLLERS

__all__ = [
    "LQRController",
    "MacKunis2009Controller",
    "PIDController",
    "CONTROLLERS",
    "Controller",
    "NeuralRobustController",
    "RobustAdaptiveController",
    "RobustController",
    "RobustOptimalController",
    "SelfTuningRobustController",
]
