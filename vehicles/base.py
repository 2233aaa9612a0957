"""The vehicle interface every backend implements (built-in simulator, MAVLink backends)."""

from __future__ import annotations

from typing import Protocol

from controller.types import Command, VehicleState


class Vehicle(Protocol):
    """A vehicle that reports its state and executes commands.

    ``state()`` returns the latest state in the controller's world frame (z up);
    ``apply(command)`` sets the command held until the next one (thrust N, world-frame rate
    rad/s, joint torque N m); ``grasp()``/``release()`` operate the gripper and return whether the
    vehicle reports success; ``close()`` releases the backend's resources.
    """

    @property
    def time(self) -> float:
        """The vehicle's clock [s]: simulated time, or the host's monotonic time on hardware."""
        ...

    def state(self) -> VehicleState: ...

    def apply(self, command: Command) -> None: ...

    def grasp(self) -> bool: ...

    def release(self) -> bool: ...

    def close(self) -> None: ...
