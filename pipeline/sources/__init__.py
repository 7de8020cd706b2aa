"""Log readers and writers, one module per format, and a registry that guesses the format."""
