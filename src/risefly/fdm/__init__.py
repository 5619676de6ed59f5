"""Real flight dynamics models as plants: JSBSim aircraft, their linearisation, closed-loop flight."""

from risefly.fdm.flight import FLY_CONTROLLERS, Flight, FlightDivergedError, fly
from risefly.fdm.jsbsim_plant import Disturbances, FlightCondition, JSBSimPlant, bundled_aircraft
from risefly.fdm.linearize import linearize

__all__ = [
    "FLY_CONTROLLERS",
    "Disturbances",
    "Flight",
    "FlightCondition",
    "FlightDivergedError",
    "JSBSimPlant",
    "bundled_aircraft",
    "fly",
    "linearize",
]
