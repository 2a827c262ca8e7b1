"""A second LLVM in the process beside the renderer's (issue 35: PyTorch died).

Mesa's lavapipe, the renderer's Vulkan driver, links ``libLLVM-15.so.1``. Before
the fix, creating an env also initialised wgpu's GL backend, whose Mesa EGL opens
its driver ``RTLD_GLOBAL``: lavapipe's LLVM then sat in the global symbol scope,
and triton's ``libtriton.so`` (PyTorch's optimizers, ``torch.compile``), whose
static initialisers call its own exported LLVM, bound those calls to lavapipe's
and crashed (``import odip; gym.make(...); import triton``: SIGSEGV). Now the
GL backend is not initialised when Vulkan gives an adapter, and the Vulkan loader
and driver live in a link-map namespace of their own (``dlmopen``), so neither
direction binds: not a later library's calls into the driver's LLVM, nor the
driver's calls into an LLVM that was in the global scope first.

PyTorch and triton (gigabytes) stay out of the suite. Two small libraries built
here with the C compiler play triton's part without crashing, so that a binding
shows as a wrong value: one defines ``LLVMIsMultithreaded`` (returning 7) and
calls it from its static initialiser, as libtriton calls its LLVM; before the
fix the call went to lavapipe's (returning 1). The other defines it in the
global scope before the env starts and counts the calls it gets: before the fix
lavapipe called it once. llvmlite (numba's LLVM, a real second LLVM) JIT-compiles
and runs a function beside the live renderer. Everything runs in a subprocess, so
that a crash fails the test instead of killing pytest.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

#: Calls its own LLVMIsMultithreaded from a static initialiser, like libtriton's.
LATE_LIB = """
int LLVMIsMultithreaded(void) { return 7; }
static int seen;
__attribute__((constructor)) static void init(void) { seen = LLVMIsMultithreaded(); }
int odip_probe_seen(void) { return seen; }
"""

#: An LLVM symbol in the global scope before the driver loads; counts the calls it gets.
EARLY_LIB = """
static int calls;
int LLVMIsMultithreaded(void) { calls++; return 1; }
int odip_probe_calls(void) { return calls; }
"""

#: The child: an env stepped, a second LLVM loaded, the env stepped again.
CHILD = """
import ctypes, os, sys
early = ctypes.CDLL(sys.argv[2], mode=os.RTLD_GLOBAL | os.RTLD_NOW) if sys.argv[2] != "-" else None
import numpy as np
import gymnasium as gym
import odip
env = gym.make(odip.envs.ENV_ID, image_size=64, support_views=2, support_size=32, pile_size=(3, 4))
env.reset(seed=0)
action = np.array([0.0, 0.0, 0.0, 0.05], dtype=np.float32)
env.step(action)
if early is not None:
    print("early library calls:", early.odip_probe_calls())
print("LLVM in the global scope:", hasattr(ctypes.CDLL(None), "LLVMContextCreate"))
late = ctypes.CDLL(sys.argv[1])
print("late library saw:", late.odip_probe_seen())
import llvmlite.binding as llvm
llvm.initialize_native_target()
llvm.initialize_native_asmprinter()
module = llvm.parse_assembly("define i32 @add(i32 %a, i32 %b) {\\n  %c = add i32 %a, %b\\n  ret i32 %c\\n}")
machine = llvm.Target.from_default_triple().create_target_machine()
engine = llvm.create_mcjit_compiler(module, machine)
engine.finalize_object()
add = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_int, ctypes.c_int)(engine.get_function_address("add"))
print("llvmlite add(2, 3):", add(2, 3))
obs, *_ = env.step(action)
assert env.observation_space.contains(obs)
print("stepped again")
"""


def _build(tmp: Path, name: str, source: str) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler to build the stand-in LLVM library (scripts/system-deps.sh installs gcc)")
    src, lib = tmp / f"{name}.c", tmp / f"{name}.so"
    src.write_text(source)
    subprocess.run([cc, "-shared", "-fPIC", "-O1", "-o", str(lib), str(src)], check=True)
    return lib


def _run_child(tmp: Path, early: Path | None, **env: str) -> dict[str, str]:
    late = _build(tmp, "late_llvm", LATE_LIB)
    script = tmp / "child.py"
    script.write_text(textwrap.dedent(CHILD))
    r = subprocess.run(
        [sys.executable, str(script), str(late), str(early) if early else "-"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, **env},
    )
    assert r.returncode == 0, f"the child died (exit {r.returncode}; -11 is SIGSEGV):\n{r.stdout}\n{r.stderr[-4000:]}"
    lines = dict(line.split(": ", 1) for line in r.stdout.splitlines() if ": " in line)
    assert "stepped again" in r.stdout, r.stdout
    return lines


def test_a_second_llvm_after_the_renderer_started(tmp_path: Path) -> None:
    pytest.importorskip("llvmlite")
    out = _run_child(tmp_path, None)
    assert out["LLVM in the global scope"] == "False"
    assert out["late library saw"] == "7", "the late library's own LLVM call bound to the driver's LLVM"
    assert out["llvmlite add(2, 3)"] == "5"


def test_an_llvm_in_the_global_scope_before_the_renderer_started(tmp_path: Path) -> None:
    pytest.importorskip("llvmlite")
    early = _build(tmp_path, "early_llvm", EARLY_LIB)
    out = _run_child(tmp_path, early)
    assert out["early library calls"] == "0", "the driver's LLVM calls bound to a library in the global scope"


def test_the_stand_ins_detect_a_shared_namespace(tmp_path: Path) -> None:
    """The early stand-in does see the driver's calls when the driver shares the
    process's namespace (``ODIP_VULKAN_NAMESPACE=shared``): the test above can fail."""
    pytest.importorskip("llvmlite")
    early = _build(tmp_path, "early_llvm", EARLY_LIB)
    out = _run_child(tmp_path, early, ODIP_VULKAN_NAMESPACE="shared", WGPU_BACKEND="vulkan")
    assert out["early library calls"] != "0"


#: The child of the GL test: an env on Mesa's GL driver, then ``import triton``.
GL_CHILD = """
import warnings
import gymnasium as gym
import odip
try:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(odip.envs.ENV_ID, image_size=64, support_views=2, support_size=32, pile_size=(3, 4))
except odip.RenderError as e:
    print("no GL adapter:", e)
    raise SystemExit(0)
env.reset(seed=0)
print("warned:", any("global symbol scope" in str(w.message) for w in caught))
try:
    import triton
    print("imported triton")
except ImportError as e:
    print("ImportError:", e)
"""


def test_on_gl_a_second_llvm_is_refused_with_a_clear_error(tmp_path: Path) -> None:
    """Mesa's GL driver (``WGPU_BACKEND=gl``, or no Vulkan adapter) puts its LLVM in
    the global scope, which odip cannot undo: ``import triton`` then raises an
    ``ImportError`` naming the cause and the workarounds instead of crashing."""
    script = tmp_path / "gl_child.py"
    script.write_text(textwrap.dedent(GL_CHILD))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, env={**os.environ, "WGPU_BACKEND": "gl"})
    assert r.returncode == 0, f"the child died (exit {r.returncode}):\n{r.stdout}\n{r.stderr[-4000:]}"
    if "no GL adapter" in r.stdout:
        pytest.skip(f"Mesa's GL driver is not installed here: {r.stdout.strip()}")
    assert "warned: True" in r.stdout, r.stdout
    assert "ImportError: an LLVM (libLLVM) is in this process's global symbol scope" in r.stdout, r.stdout
    assert "mesa-vulkan-drivers" in r.stdout and "import torch and triton before" in r.stdout
