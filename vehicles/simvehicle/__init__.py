"""The MAVLink sim vehicle: the built-in simulator served as an ArduPilot or PX4 vehicle over
MAVLink (``server``), with the autopilots' flight logic emulated (``emulator``). Test
infrastructure and the dry-run server of ``aeromanip sim-vehicle``, not a backend.
"""
