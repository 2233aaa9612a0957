"""MAVLink vehicles: an ArduPilot Copter or PX4 multicopter flown by a stream of body rates and
normalised thrust, through pymavlink (``pymavlink_backend``) or MAVSDK (``mavsdk_backend``).

``backend`` is what both backends share (configuration, pre-flight, setpoints, modes, failsafe
actions, the landing command); ``telemetry`` the state sample, clock, health and gripper state;
``commands`` our side of the COMMAND_LONG / COMMAND_ACK protocol; ``link`` the pymavlink
connection; ``frames`` every ENU/NED, FLU/FRD and newtons/normalised conversion; ``autopilot``
the autopilots' modes and parameters; ``preflight`` the checks before arming;
``mission_vehicle`` a backend as a :class:`aeromanip.vehicles.vehicle.Vehicle`; ``failsafe``
the per-tick failsafe monitor.
"""
