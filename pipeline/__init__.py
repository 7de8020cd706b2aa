"""bayeslog: offline probabilistic robotics on recorded robot logs."""

__version__ = "0.1.0"
