"""Bayes filters (Probabilistic Robotics, chapters 2, 4 and 8): discrete, histogram, particle."""
