"""The maths, pure: parameters, the arm, plant, trajectory, sensors, estimator,
controller, scenarios, the in-process loop."""
