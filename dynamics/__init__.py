"""Phase dynamics, constraints, impacts, events, hybrid simulation and energy, on Pinocchio."""
