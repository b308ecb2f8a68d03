"""The bundled mock autopilot: a PX4- or ArduPilot-like SITL over UDP MAVLink (`mock-autopilot`), its physics,
and the in-process and batch simulators."""
