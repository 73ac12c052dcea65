"""MAVLink adapter for PX4 and ArduPilot; knows nothing of formations."""
