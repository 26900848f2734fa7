"""Independent references for the ray-tracing tests, as fixtures: the closed-form Lambertian
irradiance, a discretised-wall first-bounce sum (closed-form emission + the exact analytic QADA
overlap, no ray tracing) and Mitsuba's own ``path`` integrator with irradiance meters on the pads.

The plain functions are also used by ``benchmarks/bench_raytrace.py``."""
from __future__ import annotations

import tomllib

import numpy as np
import pytest

from qadasim.config import REPO_ROOT, parse_scene
from qadasim.engines.raytrace.receiver_mesh import build_receiver
from qadasim.engines.raytrace.scenes import box_faces, world_scene
from qadasim.geometry import rotation_matrix
from qadasim.sensor.qada import quadrant_powers

import mitsuba as mi  # noqa: E402, I001  (after qadasim.engines.raytrace has set Dr.Jit's environment)

pytestmark = pytest.mark.raytrace


def scene_dict(name: str) -> dict:
    """A bundled scene's TOML as a dict."""
    return tomllib.loads((REPO_ROOT / "scenes" / f"{name}.toml").read_text())


def lambertian_irradiance(led_pos, power, m, points, normals):
    """E = P (m+1)/(2π) cos^m φ cos θ / d² for LEDs pointing down (closed form) [W/m²]."""
    d = points - led_pos
    r = np.linalg.norm(d, axis=-1)
    cos_phi = np.clip(-d[..., 2] / r, 0, None)
    cos_in = np.clip(-np.einsum("...k,...k->...", d, normals) / r, 0, None)
    return power * (m + 1) / (2 * np.pi) * cos_phi**m * cos_in / r**2


def first_bounce_wall_sum(scene, pose, cells_per_m: int = 50) -> np.ndarray:
    """(L, 4) power after exactly one diffuse reflection, by quadrature over the box walls [W].

    Each wall cell (2×2 Gauss points) is a Lambertian source of radiance ρE/π; its power on each
    quadrant is the analytic QADA overlap for a distant source in that direction.
    """
    room = scene.room
    R, t = rotation_matrix(*pose[3:]), np.asarray(pose[:3], float)
    out = np.zeros((len(scene.leds), 4))
    gl = np.array([-1.0, 1.0]) / np.sqrt(3.0)
    for name, M in box_faces(room.size_m, room.center_m).items():
        mat = room.materials.floor if name == "floor" else room.materials.ceiling if name == "ceiling" \
            else room.materials.walls
        a, b = np.linalg.norm(M[:3, 0]), np.linalg.norm(M[:3, 1])
        na, nb = max(2, int(2 * a * cells_per_m)), max(2, int(2 * b * cells_per_m))
        ua = ((np.arange(na) + 0.5) / na * 2 - 1)[:, None] + gl[None] / na
        ub = ((np.arange(nb) + 0.5) / nb * 2 - 1)[:, None] + gl[None] / nb
        U, V = np.meshgrid(ua.ravel(), ub.ravel(), indexing="ij")
        X = M[:3, 3] + U.ravel()[:, None] * M[:3, 0] + V.ravel()[:, None] * M[:3, 1]
        n = M[:3, 2]
        dA = 4 * a * b / len(X)
        to_rcv = X - t
        r = np.linalg.norm(to_rcv, axis=1)
        vw = to_rcv / r[:, None]
        v = vw @ R                                   # camera frame: Rᵀ v
        cos_out = np.clip(-(vw @ n), 0, None)
        for l, led in enumerate(scene.leds):
            m = led.pattern.order
            E = lambertian_irradiance(led.position, led.power_w, m, X, np.broadcast_to(n, X.shape))
            e_plane = mat.reflectance / np.pi * E * dA * cos_out * np.clip(v[:, 2], 0, None) / r**2
            out[l] += quadrant_powers(scene.receiver, v, e_plane).sum(0)
    return out


#: pose of the Mitsuba multipath reference: (0.3, −0.2, 0.5) m, (2.9°, −5.7°, 40°)
REFERENCE_POSE = np.array([0.3, -0.2, 0.5, 0.05, -0.1, 0.7])


def mitsuba_pads_reference(sc, pose, depths, spp: int, reps: int):
    """Power on each pad from Mitsuba's ``path`` integrator with irradiance meters on the pad meshes
    (LEDs as 2 mm Lambertian disc emitters, directly visible light hidden) at ``pose``: (depth, pad)
    mean and standard error over ``reps`` seeds [W]; depth d holds the orders up to d − 1 (−1: all,
    Russian roulette)."""
    asm = build_receiver(sc.receiver)
    ws = world_scene(sc, rotation_matrix(*pose[3:]), pose[:3], asm, led_radius_m=2e-3, pad_meters=True)
    ref = np.zeros((len(depths), 4, reps))
    for k, depth in enumerate(depths):
        integ = mi.load_dict({"type": "path", "max_depth": depth, "hide_emitters": True})
        for j, sensor in enumerate(ws.sensors()):
            for rep in range(reps):
                img = mi.render(ws, sensor=sensor, integrator=integ, spp=spp, seed=rep)
                ref[k, j, rep] = float(np.asarray(img).ravel()[0]) * asm.pad_area_mm2[j] * 1e-6
    return ref.mean(-1), ref.std(-1, ddof=1) / np.sqrt(reps)


def mitsuba_multipath_reference(spp: int, reps: int):
    """Multipath per bounce and pad from Mitsuba's own ``path`` integrator with irradiance meters
    on the pad meshes (LEDs as 2 mm Lambertian disc emitters, directly visible light hidden);
    bounce k = depth (k + 1) − depth k with common random numbers, at :data:`REFERENCE_POSE`.

    Returns (scene, pose, mean (3, 4) [W], stderr (3, 4) [W]) over ``reps`` seeds.
    """
    d = scene_dict("aparicio2021-room")
    for led in d["leds"]:
        led["position_m"][2] = 3.39                     # the disc emitters must clear the ceiling
    sc = parse_scene(d)
    pose = REFERENCE_POSE
    asm = build_receiver(sc.receiver)
    ws = world_scene(sc, rotation_matrix(*pose[3:]), pose[:3], asm, led_radius_m=2e-3, pad_meters=True)
    ref = np.zeros((3, 4, reps))                        # (depth, pad, replica): cumulative
    for k, depth in enumerate((2, 3, 4)):
        integ = mi.load_dict({"type": "path", "max_depth": depth, "rr_depth": 100, "hide_emitters": True})
        for j, sensor in enumerate(ws.sensors()):
            for rep in range(reps):
                img = mi.render(ws, sensor=sensor, integrator=integ, spp=spp, seed=rep)
                ref[k, j, rep] = float(np.asarray(img).ravel()[0]) * asm.pad_area_mm2[j] * 1e-6
    per_bounce = np.diff(np.concatenate([np.zeros((1, 4, reps)), ref]), axis=0)   # (bounce, pad, rep)
    return sc, pose, per_bounce.mean(-1), per_bounce.std(-1, ddof=1) / np.sqrt(reps)


@pytest.fixture(scope="session")
def wall_sum():
    """:func:`first_bounce_wall_sum`."""
    return first_bounce_wall_sum


@pytest.fixture(scope="session")
def lambertian():
    """:func:`lambertian_irradiance`."""
    return lambertian_irradiance


@pytest.fixture(scope="session")
def mitsuba_reference():
    """:func:`mitsuba_multipath_reference`."""
    return mitsuba_multipath_reference


@pytest.fixture(scope="session")
def bundled_dict():
    """:func:`scene_dict`."""
    return scene_dict


def mitsuba_photodiode_reference(scene, position, spp: int, reps: int, depths=(2, 3, 4, -1)):
    """Reflected power on a bare photodiode facing up at ``position`` [m], from Mitsuba's own
    ``path`` integrator with an ``irradiancemeter`` on a square of the detector's area (LEDs as
    1 mm Lambertian disc emitters at their positions, which must clear the ceiling; directly
    visible light hidden).

    Returns (depths, mean [W], stderr [W]) over ``reps`` seeds: the power of all orders up to
    depth − 1 (depth −1: every order, Russian roulette from depth 5, unbiased). Orders by
    differences of depths share the seeds (common random numbers). Lambertian m = 1 patterns only.
    """
    rcv = scene.receiver
    d = {"type": "scene"}
    for name, M in box_faces(scene.room.size_m, scene.room.center_m).items():
        mats = scene.room.materials
        mat = mats.floor if name == "floor" else mats.ceiling if name == "ceiling" else mats.walls
        d[name] = {"type": "rectangle", "to_world": mi.ScalarTransform4f(M),
                   "bsdf": {"type": "diffuse", "reflectance": {"type": "uniform", "value": float(mat.reflectance)}}}
    r = 1e-3
    for k, led in enumerate(scene.leds):
        pos = np.asarray(led.position_m, float)
        T = mi.ScalarTransform4f().look_at(origin=pos.tolist(), target=(pos + led.pointing).tolist(), up=[0, 1, 0])
        d[f"led{k}"] = {"type": "disk", "to_world": T @ mi.ScalarTransform4f().scale(r),
                        "emitter": {"type": "area", "radiance": {"type": "uniform",
                                                                 "value": led.power_w / (np.pi * np.pi * r * r)}}}
    half = 0.5 * np.sqrt(rcv.area_mm2) * 1e-3
    d["pd"] = {"type": "rectangle",
               "to_world": mi.ScalarTransform4f().translate(list(position)) @ mi.ScalarTransform4f().scale([half, half, 1]),
               "bsdf": {"type": "diffuse", "reflectance": {"type": "uniform", "value": 0.0}},
               "sensor": {"type": "irradiancemeter", "film": {"type": "hdrfilm", "width": 1, "height": 1,
                                                              "pixel_format": "luminance", "rfilter": {"type": "box"}}}}
    ws = mi.load_dict(d)
    # the film accumulates a render's samples in float32: 2²³ samples in one pixel already lose
    # 0.2 %, so large counts are split into renders of ≤ 2²⁰ samples
    parts = -(-spp // SPP_PER_RENDER)
    out = np.zeros((len(depths), reps))
    for k, depth in enumerate(depths):
        integ = mi.load_dict({"type": "path", "max_depth": depth, "hide_emitters": True})
        for rep in range(reps):
            vals = [float(np.asarray(mi.render(ws, integrator=integ, spp=-(-spp // parts), seed=rep * parts + j)).ravel()[0])
                    for j in range(parts)]
            out[k, rep] = np.mean(vals) * rcv.area_mm2 * 1e-6
    return list(depths), out.mean(1), out.std(1, ddof=1) / np.sqrt(reps)


#: most samples per Mitsuba render of one irradiance meter (float32 film accumulation)
SPP_PER_RENDER = 1 << 20


@pytest.fixture(scope="session")
def mitsuba_pd_reference():
    """:func:`mitsuba_photodiode_reference`."""
    return mitsuba_photodiode_reference
