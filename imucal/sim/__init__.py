"""The MPU-6050 simulator: trajectories (poses, still, flight), the sensor error model, and the
session generator with ground truth."""
