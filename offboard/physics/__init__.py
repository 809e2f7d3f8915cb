"""Pure math of the controller: rotations, validated parameters, the IDA-PBC law. No I/O, no clocks."""

from offboard.physics.idapbc import ControllerInputError, ControlOutput, IdaPbcController
from offboard.physics.params import DesiredPhysics, ParameterError, VehicleParams, check_compatible

__all__ = [
    "ControlOutput",
    "ControllerInputError",
    "DesiredPhysics",
    "IdaPbcController",
    "ParameterError",
    "VehicleParams",
    "check_compatible",
]
