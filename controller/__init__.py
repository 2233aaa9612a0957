"""Pure math of the decoupled aerial-manipulation controller (Pereira, Zanella, Dimarogonas,
IROS 2016), as corrected by the implementation spec. No I/O, no clock."""

from controller.bounded_di import BoundedLaw, DIEval, SaturatedDoubleIntegrator
from controller.decoupled import ControlInternals, ControlOutput, DecoupledController
from controller.params import Gains, ParameterError, VehicleParams
from controller.references import CircleRef, CompositeRef, FixedDirRef, PointRef, SwingDirRef, fig2_reference
from controller.types import Command, RefSample, VehicleState

__all__ = [
    "BoundedLaw", "CircleRef", "Command", "CompositeRef", "ControlInternals", "ControlOutput",
    "DIEval", "DecoupledController", "FixedDirRef", "Gains", "ParameterError", "PointRef",
    "RefSample", "SaturatedDoubleIntegrator", "SwingDirRef", "VehicleParams", "VehicleState",
    "fig2_reference",
]
