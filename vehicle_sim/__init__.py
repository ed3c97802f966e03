"""The bundled vehicle simulator: a physics world and ArduPilot-Rover-like MAVLink boats."""
