"""safecli: experiment runner for safe RL with learned safety masks.

The Python API (`train`, `metrics`, `load_policy`, `RunInfo`) lives in `safecli.api` and is
re-exported here lazily, so ``import safecli.domains`` stays light (no pandas, no torch).
"""

import sys

__version__ = "0.1.0"

# gym.make("safecli:safecli/SubHunt-v0") imports this package: register the envs then.
# Only when gymnasium is already loaded, so the CLI does not pay for importing it.
if "gymnasium" in sys.modules:
    import safecli.domains  # noqa: F401

_API = ("train", "metrics", "load_policy", "RunInfo")
__all__ = [*_API, "__version__"]


def __getattr__(name: str):
    if name in _API:
        from safecli import api

        return getattr(api, name)
    raise AttributeError(f"module 'safecli' has no attribute {name!r}")
