"""Execution on the robot: the Inspire hand over Modbus, its simulator, FAFM closing and the
arm's flange target."""
