"""``--compensate`` on ``aeromanip run`` and ``aeromanip sim``: the compensation stage with the
response of the simulated vehicle's dynamics, identified from the vehicle's own responses
(:mod:`aeromanip.vehicles.identification`; stored for the shipped presets, identified on the spot
for any other dynamics), plus the prediction over the hold interval."""

from __future__ import annotations

from collections.abc import Callable

from aeromanip.controller.compensation import VehicleResponse
from aeromanip.vehicles.dynamics import VehicleDynamics
from aeromanip.vehicles.identification import identified


def identified_compensation(dynamics: VehicleDynamics, echo: Callable[[str], None] = print) -> VehicleResponse:
    """The identified response of ``dynamics``, each channel's model told through ``echo``."""
    name = dynamics.name or dynamics.kind
    echo(f"compensation: the response of the {name} dynamics, identified from its own responses:")
    ident = identified(dynamics)
    for line in ident.summary_lines():
        echo(f"  {line}")
    return ident.response
