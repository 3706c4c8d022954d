"""Register the environments with gymnasium in either import order, without importing it.

gymnasium 1.x has no plugin loader (its entry-point plugins were removed in 1.0), so an
installed package cannot register itself at ``import gymnasium``. What a user can rely on:
after ``import safecli`` (or ``gym.make("safecli:safecli/…")``, which imports it),
``gym.make("safecli/…")`` works whether gymnasium was imported before or after. If gymnasium
is loaded already, the environments are registered now; otherwise a one-shot import hook
registers them right after gymnasium finishes importing, so the CLI, which never imports
gymnasium, does not pay for it.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from types import ModuleType


def register_envs() -> None:
    """Register every domain under ``safecli/…`` (imports gymnasium)."""
    import safecli.domains  # noqa: F401  (registers on import)


def register_when_gymnasium_loads() -> None:
    """Register now if gymnasium is loaded, else once it is."""
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _GymnasiumFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _GymnasiumFinder())


class _GymnasiumFinder(importlib.abc.MetaPathFinder):
    """Finds gymnasium with the other finders, and wraps its loader to register after it."""

    def find_spec(self, fullname, path, target=None):
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one shot, and no recursion in the lookup below
        spec = importlib.util.find_spec(fullname)
        if spec is not None and spec.loader is not None:
            spec.loader = _RegisterAfterLoader(spec.loader)
        return spec


class _RegisterAfterLoader(importlib.abc.Loader):
    def __init__(self, loader: importlib.abc.Loader):
        self._loader = loader

    def __getattr__(self, name: str):  # get_resource_reader, is_package, …
        return getattr(self._loader, name)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._loader.exec_module(module)
        try:
            register_envs()
        except Exception as exc:  # never break the user's `import gymnasium`
            warnings.warn(f"safecli could not register its environments: {exc}", stacklevel=2)
