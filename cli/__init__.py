"""The bayeslog command line."""
