"""Light probes: the reflected light of a room, precomputed once, for any receiver pose and design.

The radiance reaching a point x after one or more reflections, L_l(x, ω) (per LED l, every order,
converged), is smooth in x and ω and does not depend on the receiver. It is kept as real
spherical-harmonic coefficients c_l(x) (:mod:`qadasim.engines.sh`, degree ``degree``) on a grid of
probe points over the receiver's volume: the floor region of the scene's pose grid, at the
scene grid's height and at any further heights asked for. The power a receiver element j
collects is then

    P_jl = ∫ L_l(x, ω) K_j(Rᵀω) dω = Σ_lm c_l,lm(x) · (D(R) k_j)_lm ,

K_j(ω) the element's angular response in the body frame (effective area × cos θ [m²]), k_j its
coefficients and D(R) the rotation of the pose (:func:`qadasim.engines.sh.rotate`): a rotation
re-indexes coefficients, and a new aperture design is a new k_j, not new ray tracing. Between
probe points c is interpolated trilinearly.

Building (:func:`qadasim.engines.raytrace.probes.build_probes`, Mitsuba): per replica, a radiance
cache iterated to convergence, then L on a Gauss–Legendre × uniform direction quadrature at every
probe point (φ rotated at random per replica, so the replicas' spread includes the quadrature's
aliasing), projected on the harmonics. ``replicas`` independent sets give the standard errors.

Storage: an ``.npz`` with the coefficients and a JSON identity — the room, the LEDs (and the
content of every file they name), the probe options and the qadasim version. Probes are looked up
in the probe cache (``$QADASIM_PROBES_DIR``, else ``~/.cache/qadasim/probes``) under the hash of
that identity and built when missing; a file given explicitly that does not match the scene is
refused, naming what differs.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..config import HybridOptions, Scene
from ..config.files import file_hash
from ..config.paths import file_stem
from ..errors import ProbeError
from ..geometry import rotation_matrix
from ..version import __version__
from . import sh
from .base import backend_errors

__all__ = ["ProbeSet", "ProbeError", "build", "probe_identity", "probe_grid", "probe_heights", "cache_dir", "plane_path",
           "load_probes", "get_probes", "stack", "check_inside", "reflected_power", "MAX_PLANES"]


@dataclass
class ProbeSet:
    """Spherical-harmonic coefficients of the reflected radiance on a probe grid.

    ============  ==================================================================
    xs, ys, zs    probe grid axes [m] (world frame)
    degree        harmonic degree n [-]
    coeffs        (K, Nz, Ny, Nx, L, S) float32, K replicas, S = (n+1)² [W/(m² sr)]
    led_ids       L LED ids
    identity      what the probes were built from (JSON-ready), and ``key`` its hash
    meta          build statistics (time, rays, cache orders and truncation)
    ============  ==================================================================
    """

    xs: np.ndarray
    ys: np.ndarray
    zs: np.ndarray
    degree: int
    coeffs: np.ndarray
    led_ids: list[str]
    identity: dict
    meta: dict

    @property
    def key(self) -> str:
        return self.identity["key"]

    def mean(self) -> np.ndarray:
        """The replicas' mean coefficients, (Nz·Ny·Nx, L, S), averaged in float64 and kept in float32
        (what the evaluation reads: half the memory traffic; computed once)."""
        if getattr(self, "_mean", None) is None:
            K, Nz, Ny, Nx, L, S = self.coeffs.shape
            self._mean = self.coeffs.reshape(K, Nz * Ny * Nx, L, S).astype(np.float64).mean(0).astype(np.float32)
        return self._mean

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of the probed box [m]."""
        return (np.array([self.xs[0], self.ys[0], self.zs[0]]), np.array([self.xs[-1], self.ys[-1], self.zs[-1]]))

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp.npz")     # concurrent builders never share one
        try:
            np.savez_compressed(tmp, xs=self.xs, ys=self.ys, zs=self.zs, coeffs=self.coeffs,
                                info=json.dumps({"degree": self.degree, "led_ids": self.led_ids,
                                                 "identity": self.identity, "meta": self.meta}))
            os.replace(tmp, path)
        except BaseException:           # a full disk, a refused folder: no half-written file left behind
            tmp.unlink(missing_ok=True)
            raise
        return path


# --------------------------------------------------------------------------- identity and grid
def _sha(data) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _axis(lo: float, hi: float, step: float) -> np.ndarray:
    """Nodes from lo to hi at ``step``, with two more within the first and the last step (at ¼ and
    ½ of it): next to a wall the field changes fastest (the wall's solid angle), and a grid's
    edge is often at a wall."""
    n = max(2, int(round((hi - lo) / step)) + 1)
    a = np.linspace(lo, hi, n)
    h = a[1] - a[0]
    if n > 2:
        a = np.concatenate([a, [lo + h / 4, lo + h / 2, hi - h / 2, hi - h / 4]])
    return np.unique(np.round(a, 12))


def probe_grid(scene: Scene, opts: HybridOptions) -> tuple[np.ndarray, np.ndarray]:
    """Probe axes x, y [m]: the scene grid's ranges at ``probe_step_m`` (ends included, the first
    and last step refined)."""
    g = scene.grid
    return _axis(*g.x_m, opts.probe_step_m), _axis(*g.y_m, opts.probe_step_m)


#: most probe heights found from the poses (beyond: give ``probe_heights_m`` and interpolate)
MAX_PLANES = 8


def probe_heights(scene: Scene, opts: HybridOptions, poses: np.ndarray | None = None) -> np.ndarray:
    """The probe planes' heights [m]: ``probe_heights_m`` when given, else the distinct heights of
    ``poses`` (a plane each, built once and cached), else the scene grid's height."""
    if opts.probe_heights_m:
        zs = np.array(sorted(set(opts.probe_heights_m)), float)
    elif poses is not None and len(poses):
        zs = np.unique(np.round(np.asarray(poses)[:, 2], 6))
        if len(zs) > MAX_PLANES:
            raise ProbeError(f"poses: at {len(zs)} heights (a probe plane each is built, at most {MAX_PLANES}); "
                             "give probe_heights_m (--probe-heights-m) to interpolate between fewer planes")
    else:
        zs = np.array([float(scene.grid.z_m)])
    if scene.room is not None:
        lo, hi = scene.room.bounds()
        bad = (zs < lo[2]) | (zs > hi[2])
        if bad.any():
            raise ProbeError(f"probe_heights_m: {zs[bad][0]:g} m is outside the room (0…{hi[2]:g} m)")
    return zs


def probe_identity(scene: Scene, opts: HybridOptions) -> dict:
    """What the probes depend on, every height alike: the room, the LEDs (with their files'
    content), the x-y grid, the probe options and the version; ``key`` hashes them."""
    if scene.room is None:
        raise ProbeError("room: the scene has no room, so there is no reflected light to probe "
                         "(use engine 'analytic')")
    # probes hold power, not current: an LED's spectrum (a responsivity) does not change them, and
    # leaving it out keeps the keys of probes built before spectra existed
    leds = [led.model_dump(mode="json", exclude={"spectrum"}) for led in scene.leds]
    files = {f: file_hash(f, ProbeError) for f in sorted({str(l.pattern.file) for l in scene.leds
                                                          if getattr(l.pattern, "file", None)})}
    room = scene.room.model_dump(mode="json")
    files |= {m.file: file_hash(m.file, ProbeError) for m in scene.room.meshes}
    xs, ys = probe_grid(scene, opts)
    ident = {"room": room, "leds": leds, "files": files, "spec": opts.probe_spec(),
             "grid": {"x": [float(xs[0]), float(xs[-1]), len(xs)], "y": [float(ys[0]), float(ys[-1]), len(ys)]},
             "qadasim": __version__}
    return ident | {"key": _sha(ident)[:20]}


_PARTS = {"room": "the room", "leds": "the LEDs", "files": "the LEDs' pattern files or the furniture meshes",
          "grid": "the probe grid (the scene's [grid] x-y range or probe_step_m)", "qadasim": "the qadasim version"}


def _what_differs(old: dict, new: dict) -> str:
    """The parts of two probe identities that differ, in words (a probe option by name and values)."""
    out = [_PARTS[k] for k in _PARTS if old.get(k) != new.get(k)]
    so, sn = old.get("spec") or {}, new.get("spec") or {}
    out += [f"{k} ({so.get(k)} there, {sn.get(k)} here)" for k in sorted(set(so) | set(sn)) if so.get(k) != sn.get(k)]
    return ", ".join(out) or "unknown"


def _why_build(scene: Scene, ident: dict) -> str:
    """Why a plane is built: first use, a new height, or what differs from the nearest cached probes."""
    d = cache_dir()
    stem = file_stem(scene.name)
    if d.is_dir() and any(d.glob(f"{stem}-{ident['key']}-z*.npz")):
        return "a new height"
    best = None
    for f in sorted(d.glob(f"{stem}-*.npz"))[:64] if d.is_dir() else []:
        try:
            old = _info(_npz_arrays(f, ("info",))["info"], str(f))["identity"]
        except ProbeError:
            continue
        why = _what_differs(old, ident)
        if best is None or why.count(",") < best.count(","):
            best = why
    return "first use" if best is None else f"the cached probes of {scene.name} differ in {best}"


def cache_dir() -> Path:
    """Folder of the automatic probe cache."""
    env = os.environ.get("QADASIM_PROBES_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "qadasim" / "probes"


def check_cache_dir() -> Path:
    """:func:`cache_dir`, made if missing and checked writable (a file is written and removed), so
    that an unusable folder is a one-line ProbeError naming it — and ``QADASIM_PROBES_DIR`` when
    that set it — before any probes are traced, not after."""
    d = cache_dir()
    name = f"QADASIM_PROBES_DIR={str(d)!r}" if os.environ.get("QADASIM_PROBES_DIR") else f"the probe cache {str(d)!r}"
    if d.exists() and not d.is_dir():
        raise ProbeError(f"{name}: is a file, not a folder (point QADASIM_PROBES_DIR at a writable folder)")
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=d)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise ProbeError(f"{name}: cannot write there ({e.strerror or type(e).__name__}; point QADASIM_PROBES_DIR "
                         "at a writable folder)") from None
    return d


def plane_path(scene: Scene, ident: dict, z: float) -> Path:
    """The cache file of one probe plane: in :func:`cache_dir` whatever the scene's name (made a
    file name by :func:`~qadasim.config.paths.file_stem`)."""
    return cache_dir() / f"{file_stem(scene.name)}-{ident['key']}-z{z:+.6f}.npz"


_LOADED: dict[tuple, ProbeSet] = {}


def load_probes(path: str | Path) -> ProbeSet:
    """Read a probes file (ProbeError in one line naming the file and the reason when it is missing,
    empty, truncated, damaged or not a probes file: every array is read and its shape checked); kept
    in memory while the file is unchanged, so repeated renders do not re-read it."""
    if not isinstance(path, (str, Path)):
        raise ProbeError(f"probes: a probes file (a path), got {type(path).__name__}")
    path = Path(path)
    if not path.is_file():
        raise ProbeError(f"probes: file {str(path)!r} not found (build it with qadasim probes build)")
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _LOADED:
        if len(_LOADED) >= 16:
            _LOADED.clear()
        _LOADED[key] = _read(path)
    return _LOADED[key]


#: the arrays of a probes file
_ARRAYS = ("xs", "ys", "zs", "coeffs", "info")


def _npz_arrays(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The arrays ``names`` of the ``.npz`` at ``path``, each read in full (decompressed, its CRC
    checked) in one guarded step: ProbeError naming the file and what is wrong (empty, not a zip
    archive, truncated or damaged, a plain .npy, arrays missing)."""
    what = f"probes: {path} is not a probes file"
    try:
        if path.stat().st_size == 0:
            raise ProbeError(f"{what}: the file is empty")
        with open(path, "rb") as fh:
            if fh.read(4) != b"PK\x03\x04":
                raise ProbeError(f"{what}: not an .npz (zip) archive")
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise ProbeError(f"{what}: a single .npy array, not an .npz archive")
        with z:
            missing = [k for k in names if k not in z.files]
            if missing:
                has = ", ".join(map(repr, z.files[:8])) or "none"
                raise ProbeError(f"{what}: missing array(s) {', '.join(missing)} (it has {has})")
            return {k: z[k] for k in names}
    except ProbeError:
        raise
    except Exception as e:     # only the file is read here: whatever a damaged one raises (zipfile, zlib, the
        # .npy header's parser, numpy's reader, an absurd shape's allocation) says the file is bad
        why = " ".join(str(e).split())[:160] or type(e).__name__
        raise ProbeError(f"{what}: truncated or damaged ({type(e).__name__}: {why})") from None


def _info(raw: np.ndarray, what: str) -> dict:
    """The JSON header of a probes file, checked: degree, led_ids, identity (with its key), meta."""
    if raw.ndim != 0 or raw.dtype.kind not in "US":
        raise ProbeError(f"{what}: 'info' is a {raw.dtype} array of shape {raw.shape}, not a JSON string")
    try:
        info = json.loads(str(raw))
    except ValueError:
        raise ProbeError(f"{what}: 'info' is not valid JSON") from None
    if not isinstance(info, dict):
        raise ProbeError(f"{what}: 'info' is a JSON {type(info).__name__}, not an object")
    missing = [k for k in ("degree", "led_ids", "identity", "meta") if k not in info]
    if missing:
        raise ProbeError(f"{what}: 'info' lacks {', '.join(missing)}")
    d = info["degree"]
    if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= 64:
        raise ProbeError(f"{what}: info.degree = {d!r} is not a harmonic degree (an integer 0…64)")
    ids = info["led_ids"]
    if not isinstance(ids, list) or not ids or not all(isinstance(i, str) for i in ids):
        raise ProbeError(f"{what}: info.led_ids is not a non-empty list of LED ids")
    ident = info["identity"]
    if not isinstance(ident, dict) or not isinstance(ident.get("key"), str):
        raise ProbeError(f"{what}: info.identity is not an identity with its key")
    meta = info["meta"]
    if not isinstance(meta, dict):
        raise ProbeError(f"{what}: info.meta is not an object")
    def num(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    def nums(v) -> bool:            # a (nested) list of numbers, e.g. per replica and LED
        return isinstance(v, list) and all(num(x) or nums(x) for x in v)

    for k in ("time_s", "rays", "points"):
        if meta.get(k) is not None and not num(meta[k]):
            raise ProbeError(f"{what}: info.meta.{k} = {meta[k]!r} is not a number")
    for k in ("cache_orders", "truncation_error"):
        if meta.get(k) is not None and not nums(meta[k]):
            raise ProbeError(f"{what}: info.meta.{k} is not a list of numbers")
    return info


def _read(path: Path) -> ProbeSet:
    """A probes file, every array read and checked (ProbeError naming the file and what is wrong)."""
    what = f"probes: {path} is not a probes file"
    a = _npz_arrays(path, _ARRAYS)
    info = _info(a["info"], what)
    axes = {}
    for k in ("xs", "ys", "zs"):
        v = a[k]
        if v.ndim != 1 or len(v) == 0 or v.dtype.kind not in "fiu":
            raise ProbeError(f"{what}: {k} is a {v.dtype} array of shape {v.shape}, not a 1-D axis of numbers")
        v = v.astype(np.float64)
        if not np.all(np.isfinite(v)) or np.any(np.diff(v) <= 0):
            raise ProbeError(f"{what}: {k} is not an increasing axis of finite numbers")
        axes[k] = v
    c = a["coeffs"]
    S = (info["degree"] + 1) ** 2
    want = ("K", len(axes["zs"]), len(axes["ys"]), len(axes["xs"]), len(info["led_ids"]), S)
    if c.ndim != 6 or c.shape[0] < 1 or c.shape[1:] != want[1:]:
        raise ProbeError(f"{what}: coeffs has shape {c.shape}; expected (replicas, z, y, x, LEDs, (degree+1)²) = "
                         f"({', '.join(map(str, want))}) from its axes, LEDs and degree")
    if c.dtype.kind != "f":
        raise ProbeError(f"{what}: coeffs are {c.dtype}, not floating-point numbers")
    if not np.all(np.isfinite(c)):
        raise ProbeError(f"{what}: coeffs hold NaN or infinite values")
    return ProbeSet(xs=axes["xs"], ys=axes["ys"], zs=axes["zs"], degree=info["degree"],
                    coeffs=c.astype(np.float32, copy=False), led_ids=list(info["led_ids"]),
                    identity=info["identity"], meta=info["meta"])


def stack(planes: list[ProbeSet]) -> ProbeSet:
    """One ProbeSet of several planes of the same identity (sorted by height)."""
    planes = sorted(planes, key=lambda p: float(p.zs[0]))
    if len(planes) == 1:
        return planes[0]
    first = planes[0]
    meta = {k: sum((p.meta.get(k) or 0) for p in planes) for k in ("time_s", "rays", "points")}
    meta |= {k: [v for p in planes for v in (p.meta.get(k) or [])] for k in ("cache_orders", "truncation_error")}
    meta |= {"scene": first.meta.get("scene"), "directions": first.meta.get("directions")}
    return ProbeSet(xs=first.xs, ys=first.ys, zs=np.concatenate([p.zs for p in planes]), degree=first.degree,
                    coeffs=np.concatenate([p.coeffs for p in planes], axis=1), led_ids=first.led_ids,
                    identity=first.identity, meta=meta)


def get_probes(scene: Scene, opts: HybridOptions, log: Callable[[str], None] | None = None,
               poses: np.ndarray | None = None) -> ProbeSet:
    """The probes of ``scene`` at :func:`probe_heights`: the file ``opts.probes`` (refused when
    built for another scene or options), else the probe cache, each missing plane built with a
    message (the room, LEDs, materials or options changed, or first use)."""
    ident = probe_identity(scene, opts)
    if opts.probes:
        ps = load_probes(opts.probes)
        if ps.key != ident["key"]:
            raise ProbeError(f"probes: {opts.probes} does not match this scene and these options: it differs in "
                             f"{_what_differs(ps.identity, ident)}; rebuild it with qadasim probes build")
        return ps
    say = log or (lambda m: print(m, file=sys.stderr))
    planes, missing = [], []
    for z in probe_heights(scene, opts, poses):
        path = plane_path(scene, ident, float(z))
        try:
            ps = load_probes(path) if path.is_file() else None
        except ProbeError:          # a damaged cache file is built again (and replaced)
            ps = None
        if ps is not None and ps.key == ident["key"]:
            planes.append(ps)
        else:
            missing.append(float(z))
    if missing:
        check_cache_dir()           # before the tracing, whose planes it must keep
        why = _why_build(scene, ident)
        say(f"building light probes for {scene.name} at z = {', '.join(f'{z:g}' for z in missing)} m ({why}; "
            f"cached in {cache_dir()})")
        for z in missing:
            ps = build(scene, opts, [z], ident)
            ps.save(plane_path(scene, ident, z))
            planes.append(ps)
    return stack(planes)


def build(scene: Scene, opts: HybridOptions, heights, identity: dict | None = None) -> ProbeSet:
    """Trace the probes of ``scene`` on planes at ``heights`` [m] (Mitsuba; BackendError when it
    cannot run here, ProbeError for a room the probes cannot represent)."""
    with backend_errors("light probes"):
        from .raytrace.probes import build_probes   # Mitsuba: only to build
    xs, ys = probe_grid(scene, opts)
    coeffs, zs, meta = build_probes(scene, opts, xs, ys, heights)
    return ProbeSet(xs=xs, ys=ys, zs=zs, degree=opts.degree, coeffs=coeffs, led_ids=scene.led_ids,
                    identity=identity if identity is not None else probe_identity(scene, opts), meta=meta)


# --------------------------------------------------------------------------- evaluation
def _trilinear(ps: ProbeSet, x: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The 8 (flat index, weight) pairs of trilinear interpolation on the probe grid, per point."""
    out = []
    axes = (ps.xs, ps.ys, ps.zs)
    idx, frac = [], []
    for a, v in zip(axes, x.T):
        if len(a) == 1:
            idx.append(np.zeros(len(v), int))
            frac.append(np.zeros(len(v)))
            continue
        i = np.clip(np.searchsorted(a, v, side="right") - 1, 0, len(a) - 2)
        idx.append(i)
        frac.append(np.clip((v - a[i]) / (a[i + 1] - a[i]), 0.0, 1.0))
    Nz, Ny, Nx = len(ps.zs), len(ps.ys), len(ps.xs)
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                iz = np.minimum(idx[2] + dz, Nz - 1)
                iy = np.minimum(idx[1] + dy, Ny - 1)
                ix = np.minimum(idx[0] + dx, Nx - 1)
                w = ((frac[0] if dx else 1 - frac[0]) * (frac[1] if dy else 1 - frac[1])
                     * (frac[2] if dz else 1 - frac[2]))
                out.append(((iz * Ny + iy) * Nx + ix, w))
    return out


def check_inside(ps: ProbeSet, poses: np.ndarray, tol: float = 1e-6) -> None:
    """ProbeError naming the first pose outside the probed box."""
    lo, hi = ps.bounds()
    x = poses[:, :3]
    out = np.any((x < lo - tol) | (x > hi + tol), axis=1)
    if out.any():
        i = int(np.flatnonzero(out)[0])
        raise ProbeError(f"poses: pose {i} at ({x[i, 0]:.3g}, {x[i, 1]:.3g}, {x[i, 2]:.3g}) m is outside the probed "
                         f"volume x {lo[0]:g}…{hi[0]:g}, y {lo[1]:g}…{hi[1]:g}, z {lo[2]:g}…{hi[2]:g} m "
                         f"(add its height with probe_heights_m)")


def reflected_power(ps: ProbeSet, poses: np.ndarray, k_body: np.ndarray, chunk: int = 256,
                    stderr: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Reflected power per pose, LED and element, and its standard error over the replicas [W]
    (None unless ``stderr``; evaluated at the probe point nearest each pose, since the error
    varies slowly and interpolating every replica would cost more than the power).

    ``k_body`` (S, Q): the elements' angular-response coefficients [m²]. Rotations shared by many
    poses (a grid at a few yaws) are rotated once."""
    poses = np.asarray(poses, float)
    check_inside(ps, poses)
    n = ps.degree
    K, Nz, Ny, Nx, L, S = ps.coeffs.shape
    Q = k_body.shape[1]
    flat = ps.coeffs.reshape(K, Nz * Ny * Nx, L, S)
    mean = ps.mean()
    ang = np.round(poses[:, 3:6], 12)
    uniq, inv = np.unique(ang, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    R = rotation_matrix(uniq[:, 0], uniq[:, 1], uniq[:, 2])
    kw = sh.rotate(k_body, R, n, dtype=np.float32).transpose(1, 0, 2)   # (U, S, Q)
    P = len(poses)
    power = np.zeros((P, L, Q))
    rep = np.zeros((K, P, L, Q)) if stderr else None

    def one(p0: int) -> None:
        sl = slice(p0, min(P, p0 + chunk))
        corners = _trilinear(ps, poses[sl, :3])
        kk = kw[inv[sl]]                                              # (p, S, Q)
        i0, w0 = corners[0]
        c = w0.astype(np.float32)[:, None, None] * mean[i0]           # (p, L, S)
        for i, w in corners[1:]:
            c += w.astype(np.float32)[:, None, None] * mean[i]
        power[sl] = c @ kk
        if stderr:      # a slowly varying error: the replicas at the nearest probe point
            wts = np.stack([w for _, w in corners])                    # (8, p)
            idx = np.stack([i for i, _ in corners])[np.argmax(wts, axis=0), np.arange(wts.shape[1])]
            rep[:, sl] = flat[:, idx] @ kk[None]                          # (K, p, L, S) float32

    starts = range(0, P, chunk)
    nw = min(os.cpu_count() or 1, len(starts))
    if nw > 1:          # numpy releases the GIL in the products: one thread per core
        with ThreadPoolExecutor(nw) as pool:
            list(pool.map(one, starts))
    else:
        for p0 in starts:
            one(p0)
    return power, (rep.std(0, ddof=1) / np.sqrt(K) if stderr else None)
