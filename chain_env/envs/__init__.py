"""Environment classes: one module per environment."""
