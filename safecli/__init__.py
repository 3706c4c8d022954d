"""safecli: experiment runner for safe RL with learned safety masks.

The Python API (`train`, `metrics`, `load_policy`, `RunInfo`) lives in `safecli.api` and is
re-exported here lazily, so ``import safecli.domains`` stays light (no pandas, no torch).
"""

from safecli import gym_hook as _gym_hook

__version__ = "0.1.0"

# gym.make("safecli/…") after `import safecli`, in either import order (safecli.gym_hook).
_gym_hook.register_when_gymnasium_loads()

_API = ("train", "metrics", "load_policy", "RunInfo")
__all__ = [*_API, "__version__"]


def __getattr__(name: str):
    if name in _API:
        from safecli import api

        return getattr(api, name)
    raise AttributeError(f"module 'safecli' has no attribute {name!r}")


def __dir__() -> list[str]:
    # The lazy API names too, so dir() and tab completion show them.
    return sorted({*globals(), *__all__})
