"""FR3 + Franka Hand description (data package)."""
