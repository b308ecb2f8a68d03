"""MAVLink over UDP / serial (transport) and the PX4 / ArduPilot dialects (autopilots)."""
