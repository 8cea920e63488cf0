"""The failure report: what fails, why, what the camera saw, how the failures cluster."""
