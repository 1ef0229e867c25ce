"""Compile, cache, load and register the fused kernels (XLA FFI; CPU, and the pair pass for CUDA).

The sources ship with the package.  At first use they are compiled with the system's
C++ compiler (``$CXX``, default ``g++``) against the XLA FFI headers jaxlib ships
(``jax.ffi.include_dir()``) into JAXDEM_CACHE_DIR/kernels, under a name that hashes the
source, the headers' version, the compiler and the host's CPU flags; later processes
load the cached library (milliseconds).  Nothing is built at install time, so a
``pip install`` needs no compiler: without one the kernels are unavailable and
``kernel = "auto"`` takes the XLA pass.

The pair pass and the walls' pass also have CUDA sources (pairs.cu,
walls.cu), built with nvcc (``$NVCC``) the same way by :func:`load_cuda`.  On a GPU,
``kernel = "fused"`` runs those two as kernels and the list rebuild and the bodies as
their XLA passes (:func:`as_kernel`); ``"auto"`` takes the XLA path there, the fused
one not having been measured on a GPU.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import importlib.metadata
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

import jax

from jaxdem.engine.cache import cache_dir

SOURCES = ("pairs.cc", "bodies.cc", "walls.cc", "neighbors.cc")
# included by the sources: part of the library's hash
HEADERS = ("contact_laws.h", "pair_slot.h", "pair_ffi.h", "wall_slot.h", "wall_ffi.h", "worst_block.cuh")
# handler symbol in the library -> FFI target name
TARGETS = {"JaxdemPairPassF64": "jaxdem_pair_pass_f64", "JaxdemPairPassF32": "jaxdem_pair_pass_f32",
           "JaxdemWallPassF64": "jaxdem_wall_pass_f64", "JaxdemWallPassF32": "jaxdem_wall_pass_f32",
           "JaxdemRebuildF64": "jaxdem_rebuild_f64", "JaxdemRebuildF32": "jaxdem_rebuild_f32",
           **{f"JaxdemBody{k.title()}F{b}": f"jaxdem_body_{k}_f{b}" for k in ("rotation", "spheres", "wrench") for b in (64, 32)}}
FLAGS = ("-O3", "-std=c++17", "-shared", "-fPIC", "-march=native", "-fno-math-errno")
# The CUDA sources (nvcc): the pair pass and the walls' pass, sharing
# their slots with pairs.cc and walls.cc (pair_slot.h, wall_slot.h), for the GPUs of
# compute capability 8.0 and 9.0 (A100, H100/H200) and as PTX for later ones.
CUDA_SOURCES = ("pairs.cu", "walls.cu")
CUDA_TARGETS = {"JaxdemPairPassCudaF64": "jaxdem_pair_pass_f64", "JaxdemPairPassCudaF32": "jaxdem_pair_pass_f32",
                "JaxdemWallPassCudaF64": "jaxdem_wall_pass_f64", "JaxdemWallPassCudaF32": "jaxdem_wall_pass_f32"}
CUDA_FLAGS = ("-O3", "-std=c++17", "-shared", "-Xcompiler", "-fPIC", "--expt-relaxed-constexpr",
              "-gencode", "arch=compute_80,code=sm_80", "-gencode", "arch=compute_90,code=sm_90",
              "-gencode", "arch=compute_90,code=compute_90")


class KernelUnavailable(RuntimeError):
    """The fused kernels cannot be built or loaded here (the message says why)."""


def _compiler() -> str:
    cxx = os.environ.get("CXX", "g++")
    if shutil.which(cxx) is None:
        raise KernelUnavailable(f"no C++ compiler: {cxx!r} is not on PATH (set $CXX, or use kernel = \"xla\")")
    return cxx


def _cpu_flags() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return line
    except OSError:
        pass
    return platform.processor()


def library_path() -> Path:
    """Where the compiled library for this source, jaxlib, compiler and CPU lives."""
    here = Path(__file__).parent
    h = hashlib.sha256()
    for s in SOURCES + HEADERS:
        h.update((here / s).read_bytes())
    h.update(importlib.metadata.version("jaxlib").encode())  # the FFI headers' version
    h.update(" ".join(FLAGS).encode())
    h.update(_compiler().encode())
    h.update(_cpu_flags().encode())
    return cache_dir() / "kernels" / f"jaxdem_kernels-{h.hexdigest()[:20]}.so"


def compile_library(out: Path) -> None:
    """Compile the sources into ``out`` (atomically: concurrent processes may race)."""
    _compile([_compiler(), *FLAGS], SOURCES, out)


def _nvcc() -> str:
    nvcc = os.environ.get("NVCC", "nvcc")
    if shutil.which(nvcc) is None:
        raise KernelUnavailable(f"no CUDA compiler: {nvcc!r} is not on PATH (set $NVCC, or $JAXDEM_CUDA_KERNELS to a "
                                "library built elsewhere)")
    return nvcc


def cuda_library_path() -> Path:
    """Where the CUDA library for this source, jaxlib and nvcc lives; $JAXDEM_CUDA_KERNELS
    names one built elsewhere (a GPU machine without nvcc)."""
    if os.environ.get("JAXDEM_CUDA_KERNELS"):
        return Path(os.environ["JAXDEM_CUDA_KERNELS"])
    here = Path(__file__).parent
    h = hashlib.sha256()
    for s in CUDA_SOURCES + HEADERS:
        h.update((here / s).read_bytes())
    h.update(importlib.metadata.version("jaxlib").encode())
    h.update(" ".join(CUDA_FLAGS).encode())
    h.update(subprocess.run([_nvcc(), "--version"], capture_output=True, text=True).stdout.encode())
    return cache_dir() / "kernels" / f"jaxdem_kernels_cuda-{h.hexdigest()[:20]}.so"


def compile_cuda_library(out: Path) -> None:
    """Compile the CUDA sources into ``out`` with nvcc (no GPU needed to build)."""
    _compile([_nvcc(), *CUDA_FLAGS], CUDA_SOURCES, out)


def _compile(compiler, sources, out: Path) -> None:
    here = Path(__file__).parent
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    cmd = [*compiler, "-I", jax.ffi.include_dir(), *(str(here / s) for s in sources), "-o", tmp]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise KernelUnavailable("compiling the fused kernels failed:\n" + " ".join(cmd) + "\n" + res.stderr[-4000:])
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _load(path: Path, compile_to, targets: dict, platform: str) -> ctypes.CDLL:
    """The library at ``path`` (made by ``compile_to(path)`` if absent), its handlers
    registered as FFI targets for ``platform``."""
    if not path.exists():
        compile_to(path)
    try:
        lib = ctypes.cdll.LoadLibrary(str(path))
    except OSError as e:
        raise KernelUnavailable(f"loading {path} failed: {e}") from e
    for symbol, target in targets.items():
        jax.ffi.register_ffi_target(target, jax.ffi.pycapsule(getattr(lib, symbol)), platform=platform)
    return lib


@functools.cache
def load() -> ctypes.CDLL:
    """The kernels' library, compiled if not cached, with its FFI targets registered
    (CPU).  Raises :class:`KernelUnavailable` where that cannot be done."""
    return _load(library_path(), compile_library, TARGETS, "cpu")


@functools.cache
def load_cuda() -> ctypes.CDLL:
    """The CUDA library (the pair pass), compiled if not cached, its FFI targets registered
    for CUDA under the CPU kernels' names, so that one ffi_call serves both.  Raises
    :class:`KernelUnavailable` where that cannot be done."""
    return _load(cuda_library_path(), compile_cuda_library, CUDA_TARGETS, "CUDA")


def load_for(backend: str):
    """The library of the kernels for ``backend`` ("cpu", or "gpu" for CUDA's)."""
    return load_cuda() if backend in ("gpu", "cuda") else load()


# the parts of the step with a CUDA source: on a GPU the fused path runs these as kernels
# and the others (the list rebuild, the bodies) as their XLA passes
CUDA_PARTS = ("pairs", "walls")


PARTS = ("pairs", "walls", "rebuild", "bodies")


def kernel_parts(spec) -> list[str]:
    """The parts of the step (:data:`PARTS`) this spec runs as kernels on the default
    backend (a summary's ``kernel_parts``): all with ``kernel = "fused"`` on the CPU, the
    CUDA ones on a GPU, none with ``"xla"``."""
    return [p for p in PARTS if as_kernel(spec, p)]


def as_kernel(spec, part: str) -> bool:
    """Whether the step runs ``part`` ("pairs", "walls", "rebuild" or "bodies") by its
    kernel: with ``kernel = "fused"``, every part on the CPU, the parts of
    :data:`CUDA_PARTS` on a GPU (the default backend when the step is traced)."""
    return spec.kernel == "fused" and (jax.default_backend() == "cpu" or part in CUDA_PARTS)


def available() -> str | None:
    """None if the kernels run here (the default backend is the CPU and they build and
    load), else why not."""
    if jax.default_backend() != "cpu":
        return f"the fused kernels are built for the CPU; this backend is {jax.default_backend()!r}"
    try:
        load()
    except KernelUnavailable as e:
        return str(e)
    return None


def cuda_available() -> str | None:
    """None if the CUDA kernels (the pair and wall passes) build, or load, here, else why
    not.  Building needs nvcc, not a GPU."""
    try:
        load_cuda()
    except KernelUnavailable as e:
        return str(e)
    return None


KERNEL_CHOICES = ("auto", "xla", "fused")


def resolve(choice: str, spec) -> str:
    """The pass a scene runs for ``[contact] kernel = choice``: "xla" as asked; "fused"
    where the kernel covers the spec's laws and runs here, on the CPU or a GPU (else
    ValueError, saying why); "auto": on the CPU "fused" where it can, else "xla"; on a
    GPU "xla" (the fused path runs there when asked for, but has not been measured)."""
    from jaxdem.engine.kernels.laws import unsupported

    if choice not in KERNEL_CHOICES:
        raise ValueError(f"contact.kernel = {choice!r} is not one of {KERNEL_CHOICES}")
    gpu = jax.default_backend() in ("gpu", "cuda")
    if choice == "xla" or (gpu and choice == "auto"):
        return "xla"
    why = unsupported(spec) or (cuda_available() if gpu else available())
    if why and choice == "fused":
        raise ValueError(f"contact.kernel = \"fused\" cannot run: {why}")
    return "xla" if why else "fused"
