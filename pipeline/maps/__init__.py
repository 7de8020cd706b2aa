"""Occupancy grid maps: load and save, distance transforms, ray casting, mapping."""
