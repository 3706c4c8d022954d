"""Numbers that do not depend on the CPU: MKL's conditional numerical reproducibility.

torch's CPU wheel does its float32 GEMMs (``bmm``/``baddbmm``, every layer of
`StackedMLP`) in Intel MKL, and MKL picks its kernels by CPU (AVX-512 here, AVX2 on
another machine): the same seed then gives different rounding, and after a few thousand
SGD steps different policies and different Table-1 numbers. ``MKL_CBWR=COMPATIBLE``
makes MKL take one code path on every x86 CPU. It must be in the environment before
MKL's first call, so `set_default` runs from ``safecli/__init__.py``, before any torch
import; a value the user set (e.g. ``MKL_CBWR=AUTO``: fastest, CPU-dependent) wins.

`provenance` reads back what MKL actually uses (the variable is no proof if torch had
already run a GEMM when safecli was imported) and goes into every run's provenance.
"""

from __future__ import annotations

import os

DEFAULT_CBWR = "COMPATIBLE"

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
_STRICT = 0x10000


def set_default() -> None:
    """``MKL_CBWR=COMPATIBLE`` unless the environment already says otherwise."""
    os.environ.setdefault("MKL_CBWR", DEFAULT_CBWR)


def _mkl_service():
    """MKL's service functions inside torch's own library (linked statically), or None."""
    import ctypes

    import torch

    lib = os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so")
    try:
        handle = ctypes.CDLL(lib)
        get, auto = handle.mkl_serv_cbwr_get, handle.mkl_serv_cbwr_get_auto_branch
    except (OSError, AttributeError):
        return None
    get.restype, get.argtypes, auto.restype = ctypes.c_int, [ctypes.c_int], ctypes.c_int
    return get, auto


def _name(code: int) -> str:
    base = _CBWR_NAMES.get(code & ~_STRICT, f"code {code}")
    return base + (",STRICT" if code & _STRICT else "")


def provenance() -> dict[str, str | None]:
    """Flat strings for a run's versions record: the variable, MKL's effective mode, the
    branch MKL would pick on this CPU, torch's own kernel level, and the CPU model."""
    import torch

    out: dict[str, str | None] = {
        "MKL_CBWR": os.environ.get("MKL_CBWR"),
        "mkl_cbwr_effective": None,
        "mkl_cpu_branch": None,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cpu": _cpu_model(),
    }
    service = _mkl_service()
    if service is not None:
        get, auto = service
        out["mkl_cbwr_effective"] = _name(get(-1))  # MKL_CBWR_ALL
        out["mkl_cpu_branch"] = _name(auto())
    return out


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
