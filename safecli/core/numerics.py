"""Numerics modes: MKL's per-CPU kernels (fast, the default) or its CPU-independent path.

torch's CPU wheel does its float32 GEMMs (``bmm``/``baddbmm``, every layer of
`StackedMLP`) in Intel MKL, and MKL picks its kernels by CPU. Two modes, both of which
give the same numbers for the same command run twice on one machine:

* ``fast`` (the default): ``MKL_CBWR=AUTO``, MKL's conditional numerical reproducibility
  on the code path it picks for this CPU, and subnormal floats flushed to zero (FTZ/DAZ):
  run-to-run identical on one machine, different bits on another CPU model. Its GEMMs
  are about 2-3x faster than ``reproducible``'s at the sizes safecli trains; and Adam's
  first moment of a dead unit decays into the smallest subnormals and stays there (0.9
  times one ulp rounds back to one ulp), where arithmetic takes the CPU's slow path: with
  a third of them subnormal, a fused Adam step took 7x as long (docs/NUMERICS.md).
* ``reproducible``: ``MKL_CBWR=COMPATIBLE``, one code path on every x86 CPU, so a run made
  on one CPU maker's machine re-trains bit for bit on the other's (docs/NUMERICS.md).

The mode is chosen by ``--numerics`` or ``SAFECLI_NUMERICS`` and applied by `apply` in the
processes that train or evaluate, never at import: ``import safecli`` leaves the caller's
MKL alone. MKL takes a mode only before its first call in a process, so `apply` sets it
through MKL's own ``mkl_cbwr_set`` (and ``MKL_CBWR`` for child processes) and reads back
what MKL really uses; `provenance` records both with every run.
"""

from __future__ import annotations

import contextlib
import os
import re

MODES = {"fast": "AUTO", "reproducible": "COMPATIBLE"}
DEFAULT_MODE = "fast"
ENV_VAR = "SAFECLI_NUMERICS"

# mkl_cbwr_get's return codes (mkl_service.h).
_CBWR_NAMES = {
    0: "OFF",
    1: "OFF",  # MKL_CBWR_BRANCH_OFF: no reproducibility mode, kernels picked per CPU
    2: "AUTO",
    3: "COMPATIBLE",
    4: "SSE2",
    6: "SSSE3",
    7: "SSE4_1",
    8: "SSE4_2",
    9: "AVX",
    10: "AVX2",
    11: "AVX512_MIC",
    12: "AVX512",
    13: "AVX512_MIC_E1",
    14: "AVX512_E1",
}
_CODES = {"AUTO": 2, "COMPATIBLE": 3}
_STRICT = 0x10000

# The mode this process applied (None: `apply` has not run here).
_applied: str | None = None


class NumericsError(ValueError):
    """A numerics mode that is unknown, or that MKL can no longer take in this process."""


def resolve(mode: str | None = None) -> str:
    """The mode to use: ``mode`` if given, else ``$SAFECLI_NUMERICS``, else ``fast``."""
    chosen = mode if mode is not None else os.environ.get(ENV_VAR) or DEFAULT_MODE
    chosen = chosen.strip().lower()
    if chosen not in MODES:
        source = "--numerics" if mode is not None else ENV_VAR
        raise NumericsError(
            f"{source}: unknown numerics mode {chosen!r} (choose from {', '.join(MODES)})"
        )
    return chosen


def apply(mode: str | None = None) -> str:
    """Put MKL in ``mode`` for this process (and its children) before it trains.

    Idempotent. Raises `NumericsError` where MKL has already run in another mode in this
    process (a user's torch code ran a GEMM first) and ``reproducible`` was asked for: its
    promise would not hold. ``fast`` then goes on with MKL's mode as it is, recorded.
    """
    global _applied
    mode = resolve(mode)
    cbwr = MODES[mode]
    os.environ["MKL_CBWR"] = cbwr  # children (spawned job processes) start in it
    service = _mkl_service()
    if service is not None:
        get, _auto, set_ = service
        if _name(get(-1)) != cbwr and set_(_CODES[cbwr]) != 0 and mode == "reproducible":
            raise NumericsError(
                "numerics 'reproducible': MKL already runs in mode "
                f"{_name(get(-1))} in this process (torch ran a matrix product before "
                "safecli trained); start Python with MKL_CBWR=COMPATIBLE, or train through "
                "the safecli command"
            )
    _applied = mode
    return mode


@contextlib.contextmanager
def computing():
    """While training or evaluating: subnormals flushed to zero (FTZ/DAZ) in the fast mode,
    kept in the reproducible one; afterwards this thread's previous state. Scoped, not
    set by `apply`, so the caller's own code (and libraries such as hypothesis, which
    refuse to run with FTZ on) keep IEEE subnormals. Per thread: a job computes in the
    thread that runs it (one torch thread per job)."""
    import torch

    before = _flushing()
    torch.set_flush_denormal(_applied == "fast")
    try:
        yield
    finally:
        torch.set_flush_denormal(before)


def _flushing() -> bool:
    import torch

    return bool(torch.tensor([1e-39], dtype=torch.float32).mul(1.0).item() == 0.0)


def mode_of(versions: dict | None) -> str | None:
    """The mode a run was trained in, from its recorded versions; runs from before the
    modes existed by MKL's effective mode (COMPATIBLE: reproducible, AUTO: fast; MKL's
    unset default is neither: ``"mkl-default"``). None where nothing was recorded."""
    if not versions:
        return None
    if versions.get("numerics"):
        return versions["numerics"]
    effective = (versions.get("mkl_cbwr_effective") or "").split(",")[0]
    by_cbwr = {cbwr: mode for mode, cbwr in MODES.items()}
    if effective in by_cbwr:
        return by_cbwr[effective]
    return "mkl-default" if effective == "OFF" else None


def check_resume(state: dict | None, path) -> None:
    """Refuse to resume, in this process's mode, a checkpoint saved in another: the run
    would mix two modes' numbers. Checkpoints from before the modes existed say nothing."""
    saved = (state or {}).get("numerics")
    if saved is not None and saved != _applied:
        raise NumericsError(
            f"{path} was saved under numerics {saved!r}, this process runs {_applied!r}: "
            f"resume with --numerics {saved} (or SAFECLI_NUMERICS={saved})"
        )


def applied() -> str | None:
    """The mode `apply` put this process in, or None where it has not run."""
    return _applied


def _mkl_service():
    """MKL's service functions inside torch's own library (linked statically), or None."""
    import ctypes

    import torch

    lib = os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so")
    try:
        handle = ctypes.CDLL(lib)
        get, auto = handle.mkl_serv_cbwr_get, handle.mkl_serv_cbwr_get_auto_branch
        set_ = handle.mkl_serv_cbwr_set
    except (OSError, AttributeError):
        return None
    get.restype, get.argtypes, auto.restype = ctypes.c_int, [ctypes.c_int], ctypes.c_int
    set_.restype, set_.argtypes = ctypes.c_int, [ctypes.c_int]
    return get, auto, set_


def _name(code: int) -> str:
    base = _CBWR_NAMES.get(code & ~_STRICT, f"code {code}")
    return base + (",STRICT" if code & _STRICT else "")


def provenance() -> dict[str, str | None]:
    """Flat strings for a run's versions record: the mode applied, the variable, MKL's
    effective mode, the branch MKL would pick on this CPU, torch's own kernel level, and
    the CPU model."""
    import torch

    out: dict[str, str | None] = {
        "numerics": _applied,
        "flush_denormal": None if _applied is None else str(_applied == "fast").lower(),
        "MKL_CBWR": os.environ.get("MKL_CBWR"),
        "mkl_cbwr_effective": None,
        "mkl_cpu_branch": None,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "adam_kernel": "fused" if hasattr(torch, "_fused_adam_") else "plain",
        "cpu": _cpu_model(),
    }
    service = _mkl_service()
    if service is not None:
        get, auto, _set = service
        out["mkl_cbwr_effective"] = _name(get(-1))  # MKL_CBWR_ALL
        out["mkl_cpu_branch"] = _name(auto())
    return out


def cpu_kind() -> str:
    """A short name for what decides ``fast``'s rounding here: the CPU model and the
    kernel levels of MKL and torch (a fixture of ``fast`` numbers holds for one kind)."""
    seen = provenance()
    parts = [seen["cpu"] or "unknown-cpu", seen["mkl_cpu_branch"] or "no-mkl"]
    parts.append(seen["torch_cpu_capability"] or "")
    return re.sub(r"[^a-z0-9]+", "-", "-".join(parts).lower()).strip("-")


def _cpu_model() -> str | None:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or None
