"""Offboard SMC + disturbance-observer trajectory control for PX4 / ArduPilot multicopters (`offboard`)."""
