"""Pure state estimation: Kalman filter and measurement models."""
