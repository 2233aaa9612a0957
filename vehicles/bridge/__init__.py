"""The autopilot-in-the-loop bridge: our simulator as the physics of the real ArduPilot and PX4
firmware (ArduPilot's JSON interface, PX4's ``simulator_mavlink``), with sensor synthesis,
lockstep and the firmware parameters that match the physics."""
