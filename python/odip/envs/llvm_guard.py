"""A clear error instead of a crash when an LLVM sits in the global symbol scope.

The renderer keeps Mesa's Vulkan driver and its LLVM out of the process's symbol
scope (``odip_env::render``, ``driver.rs``). Where no Vulkan adapter is found
(or ``WGPU_BACKEND=gl``) it renders with Mesa's GL driver instead, whose EGL
loads the driver and its ``libLLVM`` with ``RTLD_GLOBAL``. A second LLVM loaded
after that, such as triton's ``libtriton.so`` (PyTorch's ``torch.compile`` and
optimizers), binds its own LLVM calls to that one and crashes the process in its
static initialisers. :func:`guard` then makes ``import triton`` raise an
``ImportError`` that says so (PyTorch treats a failing triton import as "no
triton" and goes on without it) and warns once.
"""

from __future__ import annotations

import ctypes
import importlib.abc
import sys
import warnings
from typing import Any

__all__ = ["global_llvm", "guard", "MESSAGE"]

MESSAGE = (
    "an LLVM (libLLVM) is in this process's global symbol scope, most likely Mesa's GL driver, which odip's "
    "renderer uses when no Vulkan adapter is found (or WGPU_BACKEND=gl); a second LLVM loaded now (triton: "
    "PyTorch's torch.compile and optimizers) would crash the process, so odip refuses `import triton`. "
    "Workarounds: install Mesa's Vulkan driver (Debian: mesa-vulkan-drivers libvulkan1), which odip loads in "
    "a symbol namespace of its own, or import torch and triton before creating the first odip environment"
)


def global_llvm() -> bool:
    """Whether the process's global symbol scope defines LLVM's C API."""
    try:
        return hasattr(ctypes.CDLL(None), "LLVMContextCreate")
    except OSError:
        return False


class _RefuseTriton(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname: str, path: Any, target: Any = None) -> None:
        if fullname == "triton" or fullname.startswith("triton."):
            raise ImportError(MESSAGE, name=fullname)
        return None


def guard() -> None:
    """After a renderer started: when an LLVM is in the global scope and triton is
    not loaded yet, make ``import triton`` raise :data:`MESSAGE` and warn once."""
    if "triton" in sys.modules or any(isinstance(f, _RefuseTriton) for f in sys.meta_path) or not global_llvm():
        return
    sys.meta_path.insert(0, _RefuseTriton())
    warnings.warn(MESSAGE, RuntimeWarning, stacklevel=3)
