"""opnav EKF: dynamics, measurement models and the filterpy Extended Kalman Filter wrapper."""
