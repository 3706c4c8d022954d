"""Re-export: the masking rule lives on the ground floor (safecli/core/masking.py)."""

from safecli.core.masking import SafetyMask, allowed_actions, fallback_fired

__all__ = ["SafetyMask", "allowed_actions", "fallback_fired"]
