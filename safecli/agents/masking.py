"""Re-export: the masking rule lives on the ground floor (safecli/core/masking.py)."""

from safecli.core.masking import allowed_actions, fallback_fired

__all__ = ["allowed_actions", "fallback_fired"]
