"""Robot parameters, URDF generation and per-mechanism phase schedules."""
