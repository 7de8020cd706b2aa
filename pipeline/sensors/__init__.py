"""Sensor models (Probabilistic Robotics, chapter 6): beam model, likelihood field, fitting."""
