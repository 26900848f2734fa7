"""Mitsuba 3 / Dr.Jit backend set-up: variant, LLVM discovery, threads, kernel cache, self-test.

Importing this module imports neither Dr.Jit nor Mitsuba. :func:`prepare_environment` (called by
the package's ``__init__`` before any Mitsuba module is imported) and :func:`configure` do, once
per process, in this order (the order matters: Dr.Jit reads its environment when it is first
imported):

1. ``DRJIT_CACHE_DIR`` — set to ``$XDG_CACHE_HOME/qadasim/drjit`` (``~/.cache/…``) when unset, so
   compiled kernels are reused across processes;
2. ``DRJIT_LIBLLVM_PATH`` — Dr.Jit's CPU backend needs libLLVM ≥ 17 (with Debian's default 15/16
   every kernel using min/max, i.e. every BSDF evaluation, aborts the process with
   "LLVM ERROR: Cannot select … fmaximum"). When unset, known install locations are searched and
   each candidate's version is read from the library itself (``LLVMGetVersion``); none found →
   :class:`BackendError` naming the fix (``apt-get install libllvm19``);
3. the variant — ``cuda_ad_mono`` when requested or (``variant="auto"``) when a CUDA device is
   present, else ``llvm_ad_mono``; the variant is process-wide;
4. the thread count (``dr.set_thread_count``), explicitly: the CPU count the process may use.

=================  ==============================================================
variant            ``"llvm_ad_mono"``, ``"cuda_ad_mono"``, ``"auto"`` or None (env
                   ``QADASIM_VARIANT``, else ``"auto"``)
threads            worker threads [-]; None → env ``QADASIM_THREADS``, else the CPUs
                   this process may run on
=================  ==============================================================

:func:`doctor` reports all of it and runs a tiny self-test against closed forms.
"""
from __future__ import annotations

import ctypes
import glob
import math
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from ...errors import BackendError

__all__ = ["BackendError", "BackendInfo", "configure", "info", "doctor", "find_llvm", "MIN_LLVM",
           "VARIANTS", "is_cuda", "prepare_environment"]

#: oldest libLLVM that Dr.Jit 1.5 / Mitsuba 3.9 run correctly with (fmaximum/fminimum lowering)
MIN_LLVM = (17, 0)
VARIANTS = ("llvm_ad_mono", "cuda_ad_mono")

_FIX = ("install a libLLVM >= 17, e.g. on Debian/Ubuntu: `apt-get install libllvm19` "
        "(or point DRJIT_LIBLLVM_PATH at such a libLLVM.so)")

# searched in order when DRJIT_LIBLLVM_PATH is unset; newest first
_LLVM_GLOBS = [
    "/usr/lib/{arch}/libLLVM.so.{v}*", "/usr/lib/{arch}/libLLVM-{v}.so*",
    "/usr/lib/llvm-{v}/lib/libLLVM.so*", "/usr/lib/llvm-{v}/lib/libLLVM-{v}.so*",
    "/usr/lib64/libLLVM.so.{v}*", "/usr/lib64/libLLVM-{v}.so*", "/usr/local/lib/libLLVM*.so.{v}*",
    "/opt/homebrew/opt/llvm@{v}/lib/libLLVM.dylib", "/usr/local/opt/llvm@{v}/lib/libLLVM.dylib",
]
_LLVM_VERSIONS = range(25, MIN_LLVM[0] - 1, -1)


@dataclass(frozen=True)
class BackendInfo:
    """The configured backend.

    ==============  ==========================================================
    variant         Mitsuba variant in use
    device          ``"cpu"`` (LLVM) or ``"cuda"``
    llvm_path       libLLVM the CPU backend loaded (None on CUDA if unused)
    llvm_version    its version, ``"19.1.7"``
    threads         Dr.Jit worker threads [-]
    cache_dir       Dr.Jit kernel cache folder
    mitsuba         Mitsuba version
    drjit           Dr.Jit version
    ==============  ==========================================================
    """

    variant: str
    device: str
    llvm_path: str | None
    llvm_version: str | None
    threads: int
    cache_dir: str | None
    mitsuba: str
    drjit: str


_INFO: BackendInfo | None = None


# --------------------------------------------------------------------------- LLVM discovery
def _llvm_version_of(path: str) -> tuple[int, int, int] | None:
    """Version of a libLLVM read from the library (``LLVMGetVersion``, LLVM ≥ 16), else its name."""
    try:
        lib = ctypes.CDLL(path)
    except OSError:
        return None
    try:
        f = lib.LLVMGetVersion
        a, b, c = ctypes.c_uint(), ctypes.c_uint(), ctypes.c_uint()
        f(ctypes.byref(a), ctypes.byref(b), ctypes.byref(c))
        return (a.value, b.value, c.value)
    except AttributeError:  # LLVM ≤ 15 has no LLVMGetVersion: too old anyway, read the name
        import re

        m = re.search(r"LLVM[-.]?(?:so\.)?(\d+)", os.path.basename(path))
        return (int(m.group(1)), 0, 0) if m else (0, 0, 0)


def _candidates() -> list[str]:
    import platform

    arch = {"x86_64": "x86_64-linux-gnu", "aarch64": "aarch64-linux-gnu",
            "arm64": "aarch64-linux-gnu"}.get(platform.machine(), "x86_64-linux-gnu")
    out: list[str] = []
    for v in _LLVM_VERSIONS:
        for g in _LLVM_GLOBS:
            for p in sorted(glob.glob(g.format(arch=arch, v=v)), reverse=True):
                if os.path.isfile(p) and p not in out and not p.endswith(".a"):
                    out.append(p)
    return out


def find_llvm() -> tuple[str, tuple[int, int, int]]:
    """A libLLVM ≥ :data:`MIN_LLVM`: ``DRJIT_LIBLLVM_PATH`` if set (checked), else a search.

    Raises :class:`BackendError` naming the fix when none is usable.
    """
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env:
        ver = _llvm_version_of(env)
        if ver is None:
            raise BackendError(f"DRJIT_LIBLLVM_PATH={env!r} cannot be loaded; {_FIX}")
        if ver[:2] < MIN_LLVM:
            raise BackendError(f"DRJIT_LIBLLVM_PATH={env!r} is LLVM {'.'.join(map(str, ver))}, but "
                               f"Mitsuba 3.9 / Dr.Jit 1.5 need LLVM >= {MIN_LLVM[0]} (older versions abort "
                               f"on 'fmaximum'); {_FIX}")
        return env, ver
    for p in _candidates():
        ver = _llvm_version_of(p)
        if ver is not None and ver[:2] >= MIN_LLVM:
            return p, ver
    raise BackendError(f"no usable libLLVM >= {MIN_LLVM[0]} found (Dr.Jit's CPU backend needs it; "
                       f"Debian's default libLLVM 15 aborts Mitsuba renders); {_FIX}")


def _default_cache_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "qadasim", "drjit")


def _threads_default() -> int:
    env = os.environ.get("QADASIM_THREADS")
    if env:
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


# --------------------------------------------------------------------------- configure
_ENV_ERROR: list[BackendError | None] = []


def prepare_environment() -> BackendError | None:
    """Set ``DRJIT_CACHE_DIR`` and ``DRJIT_LIBLLVM_PATH`` before Dr.Jit is first imported (once).

    Returns the LLVM discovery error, if any: fatal only for the CPU variant, so it is raised by
    :func:`configure`, not here."""
    if _ENV_ERROR:
        return _ENV_ERROR[0]
    os.environ.setdefault("DRJIT_CACHE_DIR", _default_cache_dir())
    try:
        Path(os.environ["DRJIT_CACHE_DIR"]).mkdir(parents=True, exist_ok=True)
    except OSError:
        pass  # Dr.Jit then runs without a persistent cache
    err = None
    if "drjit" not in sys.modules:
        try:
            os.environ["DRJIT_LIBLLVM_PATH"] = find_llvm()[0]
        except BackendError as e:
            err = e
    _ENV_ERROR.append(err)
    return err


def is_cuda() -> bool:
    """True when the configured variant runs on CUDA."""
    return _INFO is not None and _INFO.device == "cuda"


def configure(variant: str | None = None, threads: int | None = None) -> BackendInfo:
    """Set up Dr.Jit and Mitsuba once (see the module doc); later calls return the same info.

    A later call asking for another variant switches Mitsuba's process-wide variant (objects
    built under the old one must not be used afterwards; this package's caches are keyed by
    variant). Raises :class:`BackendError` when the backend cannot run.
    """
    global _INFO
    want = variant or os.environ.get("QADASIM_VARIANT") or "auto"
    if want not in (*VARIANTS, "auto"):
        raise BackendError(f"variant: {want!r} is not supported; choose one of {VARIANTS} or 'auto'")
    if _INFO is not None and (want in ("auto", _INFO.variant)) and threads in (None, _INFO.threads):
        return _INFO

    llvm_err = prepare_environment()
    llvm_path = os.environ.get("DRJIT_LIBLLVM_PATH")
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError as e:
        raise BackendError(f"cannot import Mitsuba/Dr.Jit ({e}); {_FIX}") from None

    if want == "auto":
        try:
            want = "cuda_ad_mono" if dr.has_backend(dr.JitBackend.CUDA) else "llvm_ad_mono"
        except Exception:  # CUDA probing fails on machines without a driver
            want = "llvm_ad_mono"
    llvm_ver = None
    try:
        if dr.has_backend(dr.JitBackend.LLVM):
            llvm_ver = ".".join(map(str, dr.detail.llvm_version()))
    except Exception:
        llvm_ver = None
    if want.startswith("llvm"):
        if llvm_err is not None:
            raise llvm_err
        if llvm_ver is None:
            raise BackendError(f"Dr.Jit's LLVM backend is unavailable; {_FIX}")
        if tuple(int(x) for x in llvm_ver.split(".")[:2]) < MIN_LLVM:
            raise BackendError(f"Dr.Jit loaded LLVM {llvm_ver} (imported before qadasim could choose); "
                               f"it needs >= {MIN_LLVM[0]}: start a new process with "
                               f"DRJIT_LIBLLVM_PATH set, or {_FIX}")
    elif not dr.has_backend(dr.JitBackend.CUDA):
        raise BackendError("variant cuda_ad_mono: no CUDA device/driver found; use llvm_ad_mono")
    if want not in mi.variants():
        raise BackendError(f"this Mitsuba build lacks the {want} variant (has {mi.variants()})")
    mi.set_variant(want)
    n = threads if threads is not None else _threads_default()
    dr.set_thread_count(int(n))
    _INFO = BackendInfo(variant=want, device="cuda" if want.startswith("cuda") else "cpu",
                        llvm_path=llvm_path, llvm_version=llvm_ver, threads=int(dr.thread_count()),
                        cache_dir=os.environ.get("DRJIT_CACHE_DIR"), mitsuba=mi.__version__,
                        drjit=dr.__version__)
    return _INFO


def info() -> BackendInfo:
    """The configured backend (configures with defaults when needed)."""
    return _INFO if _INFO is not None else configure()


# --------------------------------------------------------------------------- doctor
def _self_test() -> dict[str, Any]:
    """Two closed-form checks that exercise ray casting and a BSDF (min/max: the LLVM-15 crash).

    * sphere: rays from random origins aimed at random points of a sphere of radius r; the hit
      distance must equal the smaller root of |o + t d − c|² = r² [m];
    * diffuse BSDF: eval(wo) must equal ρ cos θ_o / π;
    * fraction of uniform parallel rays over a 2×2 square hitting a centred 1×1 rectangle: 1/4
      within the binomial error.
    """
    import mitsuba as mi
    import numpy as np

    rng = np.random.default_rng(1)
    n = 4096
    c, r = np.array([0.3, -0.2, 1.5]), 0.7
    scene = mi.load_dict({"type": "scene", "s": {"type": "sphere", "center": c.tolist(), "radius": r}})
    rect = mi.load_dict({"type": "scene", "q": {"type": "rectangle",
                                                "to_world": mi.ScalarTransform4f().translate([0, 0, 10]).scale(0.5)}})
    o = rng.normal(size=(n, 3)) * 5.0
    o[np.linalg.norm(o - c, axis=1) < 1.5 * r] += 5.0
    aim = c + r * 0.9 * rng.uniform(-1, 1, (n, 3)) / np.sqrt(3)
    d = aim - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    si = scene.ray_intersect(mi.Ray3f(mi.Point3f(*o.T.astype(np.float32)), mi.Vector3f(*d.T.astype(np.float32))))
    t = np.asarray(si.t, float)
    oc = o - c
    b = np.einsum("ij,ij->i", oc, d)
    t_ref = -b - np.sqrt(b * b - (np.einsum("ij,ij->i", oc, oc) - r * r))
    err_t = float(np.max(np.abs(t - t_ref)))

    rho = 0.6
    bsdf = mi.load_dict({"type": "diffuse", "reflectance": {"type": "uniform", "value": rho}})
    ctx = mi.BSDFContext()
    s2 = mi.SurfaceInteraction3f()
    s2.wi = mi.Vector3f(0, 0, 1)
    th = np.linspace(0.0, 1.5, 64)
    wo = mi.Vector3f(np.sin(th).astype(np.float32), 0.0, np.cos(th).astype(np.float32))
    val = np.ravel(np.asarray(bsdf.eval(ctx, s2, wo)))          # mono: one channel
    ref = rho * np.cos(th) / math.pi
    err_bsdf = float(np.max(np.abs(val - ref) / ref))

    m = 1 << 16
    u = rng.uniform(-1, 1, (m, 2))
    hit = rect.ray_test(mi.Ray3f(mi.Point3f(*u.T.astype(np.float32), 9.0), mi.Vector3f(0, 0, 1)))
    frac = float(np.mean(np.asarray(hit)))
    sig = math.sqrt(0.25 * 0.75 / m)
    ok = err_t < 1e-4 and err_bsdf < 1e-5 and abs(frac - 0.25) < 5 * sig
    return {"sphere_hit_distance_max_err_m": err_t, "diffuse_bsdf_max_rel_err": err_bsdf,
            "rectangle_hit_fraction": frac, "rectangle_expected": 0.25, "passed": bool(ok)}


def doctor(variant: str | None = None) -> dict[str, Any]:
    """Backend report and self-test, for ``qadasim doctor``; never raises.

    Returns a JSON-ready dict: ``ok`` (bool), ``variant``, ``device``, ``llvm_path``,
    ``llvm_version``, ``threads``, ``cache_dir``, ``mitsuba``, ``drjit``, ``self_test`` (dict of
    the closed-form checks, see :func:`_self_test`), and ``error``/``fix`` when something fails.
    """
    out: dict[str, Any] = {"ok": False}
    try:
        out.update(asdict(configure(variant)))
    except BackendError as e:
        out["error"] = str(e)
        out["fix"] = "apt-get install libllvm19"
        return out
    try:
        st = _self_test()
        out["self_test"] = st
        out["ok"] = bool(st["passed"])
    except Exception as e:  # report, do not crash the CLI
        out["self_test"] = {"passed": False, "error": f"{type(e).__name__}: {e}"}
    return out
