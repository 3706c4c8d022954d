"""safecli: experiment runner for safe RL with learned safety masks."""

__version__ = "0.1.0"
