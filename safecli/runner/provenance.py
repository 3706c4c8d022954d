"""Re-export: provenance lives on the ground floor (safecli/core/provenance.py)."""

from safecli.core.provenance import PACKAGES, collect

__all__ = ["PACKAGES", "collect"]
