"""CLI command groups of the model and simulation."""
