"""safecli: experiment runner for safe RL with learned safety masks."""

from safecli import numerics as _numerics

# Before anything imports torch: MKL reads MKL_CBWR when it first runs (safecli.numerics).
_numerics.set_default()

__version__ = "0.1.0"
