"""Motion models (Probabilistic Robotics, chapter 5): odometry and velocity, sampling and density."""
