"""Ray-traced engine vs truths not computed with it: closed forms, the exact analytic overlap,
a discretised-wall quadrature and Mitsuba's own path integrator."""
from __future__ import annotations

import math

import numpy as np
import pytest

from qadasim import load_scene, render
from qadasim.engines.analytic import render_analytic
from qadasim.config import RaytraceOptions


pytestmark = pytest.mark.raytrace


# --------------------------------------------------------------------------- backend
def test_doctor_reports_a_working_backend(backend):
    from qadasim.engines.raytrace.backend import MIN_LLVM, doctor

    info = doctor()
    assert info["ok"], info
    assert info["variant"] in ("llvm_ad_mono", "cuda_ad_mono")
    assert info["threads"] >= 1 and info["cache_dir"]
    if info["variant"].startswith("llvm"):
        assert tuple(int(x) for x in info["llvm_version"].split(".")[:2]) >= MIN_LLVM
    assert info["self_test"]["passed"]


def test_missing_llvm_names_the_fix(monkeypatch):
    from qadasim.engines.raytrace import backend as be

    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    monkeypatch.setattr(be, "_candidates", lambda: [])
    with pytest.raises(be.BackendError, match="apt-get install libllvm19"):
        be.find_llvm()
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", "/nonexistent/libLLVM.so")
    with pytest.raises(be.BackendError, match="libllvm19"):
        be.find_llvm()


# --------------------------------------------------------------------------- meshes and scenes
def test_receiver_meshes_have_the_exact_areas(tmp_path):
    from scipy.integrate import quad

    from qadasim.engines.raytrace.receiver_mesh import build_receiver, export

    sc = load_scene("aparicio2021")
    asm = build_receiver(sc.receiver)
    R, g2 = 3.9, 0.021
    exact, _ = quad(lambda x: max(math.sqrt(R * R - x * x) - g2, 0.0), g2, R, epsabs=1e-13)
    assert np.allclose(asm.pad_area_mm2, exact, rtol=1e-6)
    for j in range(4):
        m = asm.parts[f"pad{j + 1}"]
        assert np.all(m.face_normals[:, 2] > 0.999)          # pads face the aperture
        assert np.isclose(m.vertices[:, 2], -2.55).all()
    plate = asm.parts["plate"]
    assert math.isclose(plate.area, 12.0**2 - 2.75**2, rel_tol=1e-12)
    files = export(asm, tmp_path)
    assert {f.name for f in files} >= {"plate.ply", "housing.ply", "pad1.ply", "pad4.ply"}
    assert all(f.stat().st_size > 0 for f in files)


def test_plate_hole_passes_the_hole_fraction(backend):
    """Vertical rays over the plate: the passing fraction is hole area / plate area (thick, rotated)."""
    import mitsuba as mi

    from qadasim.engines.raytrace.receiver_mesh import plate_mesh, square_hole
    from qadasim.engines.raytrace.scenes import to_mi_mesh

    for rot, T in ((0.0, 0.0), (0.4, 0.5)):
        m = plate_mesh(square_hole(2.75, rot), 12.0, T, rot)
        sc = mi.load_dict({"type": "scene", "p": to_mi_mesh("p", m)})
        n = 400
        u = (np.arange(n) + 0.5) / n * 12 - 6
        X, Y = np.meshgrid(u, u)
        Xr = math.cos(rot) * X - math.sin(rot) * Y      # grid in the plate's own axes
        Yr = math.sin(rot) * X + math.cos(rot) * Y
        ray = mi.Ray3f(mi.Point3f(Xr.ravel().astype(np.float32), Yr.ravel().astype(np.float32), 5.0),
                       mi.Vector3f(0, 0, -1))
        passed = 1 - np.mean(np.asarray(sc.ray_test(ray)))
        assert abs(passed - 2.75**2 / 144) < 2e-3


def test_box_room_faces_point_inward(backend):
    import mitsuba as mi

    from qadasim.engines.raytrace.scenes import room_scene

    sc = load_scene("aparicio2021-room")
    room = room_scene(sc)
    o = np.array([0.2, -0.1, 1.0])
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    ray = mi.Ray3f(mi.Point3f(*np.tile(o, (6, 1)).T.astype(np.float32)), mi.Vector3f(*dirs.T.astype(np.float32)))
    si = room.ray_intersect(ray)
    t = np.asarray(si.t)
    want = np.array([1.0 - 0.2, 1.0 + 0.2, 1.0 + 0.1, 1.0 - 0.1, 3.4 - 1.0, 1.0])
    assert np.allclose(t, want, atol=1e-5)
    n = np.stack([np.asarray(si.n.x), np.asarray(si.n.y), np.asarray(si.n.z)], 1)
    assert np.allclose(n, -dirs, atol=1e-6)                   # normals face the ray origin (inside)


# --------------------------------------------------------------------------- direct light
@pytest.fixture(scope="module")
def free_space_runs(backend, random_poses):
    sc = load_scene("aparicio2021")
    poses = random_poses(120, seed=11)
    ref = render_analytic(sc, poses).power_w
    runs = {S: render(sc, poses, engine="raytrace", samples=S, source="parallel", seed=3) for S in (4096, 16384)}
    runs[RaytraceOptions().samples] = render(sc, poses, engine="raytrace", source="parallel", seed=3)   # default quality
    return sc, poses, ref, runs


def _big(ref):
    tot = ref.sum(-1, keepdims=True)
    return ref >= 0.05 * np.where(tot > 0, tot, np.inf)


def test_direct_matches_analytic_to_0p2_percent(free_space_runs):
    """≥ 100 poses, quadrants with ≥ 5 % of an LED's power, ideal thin aperture, housing on."""
    sc, poses, ref, runs = free_space_runs
    big = _big(ref)
    assert big.sum() > 1000
    rel = np.abs(runs[RaytraceOptions().samples].power_w - ref)[big] / ref[big]     # default quality
    assert rel.max() <= 2e-3, rel.max()
    rel_16k = np.abs(runs[16384].power_w - ref)[big] / ref[big]
    assert np.percentile(rel_16k, 99) <= 3e-3 and np.sqrt(np.mean(rel_16k**2)) <= 1.2e-3


def test_direct_error_shrinks_as_the_stated_stderr_predicts(free_space_runs):
    sc, poses, ref, runs = free_space_runs
    big = _big(ref)
    rms_err, rms_se = [], []
    for S, r in sorted(runs.items()):
        d = (r.direct_w - ref)[big]
        se = r.stderr_w[big]
        rms_err.append(np.sqrt(np.mean(d**2)))
        rms_se.append(np.sqrt(np.mean(se**2)))
        assert 0.6 < rms_err[-1] / rms_se[-1] < 1.6           # the stderr is honest (χ² per dof ≈ 1)
    assert rms_err[-1] < rms_err[0] / 4                        # 16× the samples: > 4× smaller error
    pred = rms_se[-1] / rms_se[0]
    assert 0.5 * pred < rms_err[-1] / rms_err[0] < 2 * pred


def test_total_los_power_is_e_times_l_squared(backend, lambertian):
    """Point source (the physics), no dead gap: spot inside the disc → ΣQ = E l² (closed form)."""
    sc = load_scene("aparicio2021").replace({"receiver.diode.gap_um": 0.0})
    poses = np.array([[0.1, 0.2, 0, 0.05, -0.03, 0.4], [-0.3, 0.1, 0.2, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0, 0, 0]])
    r = render(sc, poses, engine="raytrace", samples=16384)
    for p, pose in enumerate(poses):
        from qadasim.geometry import rotation_matrix

        R = rotation_matrix(*pose[3:])
        for l, led in enumerate(sc.leds):
            E = lambertian(led.position, led.power_w, led.pattern.order, pose[:3], R[:, 2])
            assert E > 0
            assert abs(r.direct_w[p, l].sum() / (E * 2.75e-3**2) - 1) < 1e-3
            assert r.status[p, l] == 0


def test_point_source_spot_is_larger_than_the_parallel_one(backend):
    """Rays from a point at height D spread the spot by ε = h/D about its centre: a quadrant that
    holds a sliver of width w (from the gap line to the spot edge) gains ε (l/2 / w − 1) of its
    power — an effect the analytic model's far-field (parallel-ray) assumption leaves out."""
    sc = load_scene("aparicio2021").replace({"receiver.diode.gap_um": 0.0})
    h, l, D, c = 2.55e-3, 2.75e-3, 3.4, 1.0e-3
    pose = np.array([[0.6 - D * c / h, 0.6, 0, 0, 0, 0]])          # L1's spot centred at x = −c
    a = render(sc, pose, engine="raytrace", samples=65536, source="point")
    b = render(sc, pose, engine="raytrace", samples=65536, source="parallel")
    ref = render_analytic(sc, pose).power_w
    assert np.allclose(b.direct_w[0, 0], ref[0, 0], rtol=2e-3)
    q = 0                                                          # Q1 holds x ∈ [0, l/2 − c]
    w = l / 2 - c
    pred = (h / D) * (l / 2 / w - 1)
    gain = a.direct_w[0, 0, q] / b.direct_w[0, 0, q] - 1
    assert pred < gain < 2 * pred, (gain, pred)                     # + the 1/r², cos gradients
    assert gain > 5 * np.hypot(a.stderr_w[0, 0, q], b.stderr_w[0, 0, q]) / ref[0, 0, q]


def test_thick_plate_vignetting_closed_form(backend, random_poses):
    """Square hole of side l in a plate of thickness T: the lit area is (l − T|tx|)(l − T|ty|)."""
    sc = load_scene("aparicio2021").replace({"receiver.aperture.thickness_mm": 0.5, "receiver.diode.gap_um": 0.0})
    thin = load_scene("aparicio2021").replace({"receiver.diode.gap_um": 0.0})
    poses = random_poses(40, seed=5, tilt=0.1, xy=0.6)
    r = render(sc, poses, engine="raytrace", samples=16384, source="parallel")
    r0 = render(thin, poses, engine="raytrace", samples=16384, source="parallel")
    from qadasim.engines.raytrace.direct import los

    g = los(sc, poses)
    tx, ty = g.v[..., 0] / g.v[..., 2], g.v[..., 1] / g.v[..., 2]
    want = (1 - 0.5 * np.abs(tx) / 2.75) * (1 - 0.5 * np.abs(ty) / 2.75)
    ok = r0.direct_w.sum(-1) > 0
    # spot must be inside the diode for the area law: use the analytic thin spot as a guard
    inside = np.linalg.norm(2.55 * np.stack([tx, ty], -1), axis=-1) < 3.9 - 1.375 * math.sqrt(2) - 0.1
    m = ok & inside
    assert m.sum() > 50
    ratio = r.direct_w.sum(-1)[m] / r0.direct_w.sum(-1)[m]
    assert np.all(ratio < 1)                                       # vignetting only removes light
    assert np.max(np.abs(ratio / want[m] - 1)) < 1.5e-3
    ref = render_analytic(sc, poses).power_w                          # per quadrant vs the analytic overlap
    big = _big(ref)
    assert np.percentile(np.abs(r.direct_w - ref)[big] / ref[big], 95) < 3e-3


def test_window_shortens_the_focal_length_and_transmits_fresnel(backend):
    n, tw = 1.5, 1.0
    sc = load_scene("aparicio2021").replace({"receiver.window": {"thickness_mm": tw, "refractive_index": n}})
    bare = load_scene("aparicio2021")
    # LED L1 slightly off-axis: small angles, spot inside one region, ratios linear
    poses = np.array([[0.6 - 0.05 * k, 0.6 + 0.04 * k, 0, 0, 0, 0] for k in range(1, 6)])
    rw = render(sc, poses, engine="raytrace", samples=65536, source="parallel")
    rb = render(bare, poses, engine="raytrace", samples=65536, source="parallel")
    pxw, pyw = rw.ratios()
    pxb, pyb = rb.ratios()
    h = 2.55
    h_eff = h - tw * (1 - 1 / n)                                      # paraxial slab law
    assert np.allclose(pxw[:, 0] / pxb[:, 0], h_eff / h, rtol=1e-2)
    assert np.allclose(pyw[:, 0] / pyb[:, 0], h_eff / h, rtol=1e-2)
    # total power: E l² times the slab's Fresnel transmittance (s/p, both faces)
    from qadasim.engines.raytrace.direct import los

    g = los(sc, poses)
    ci = g.v[:, 0, 2]
    ct = np.sqrt(1 - (1 - ci**2) / n**2)
    rs = ((ci - n * ct) / (ci + n * ct)) ** 2
    rp = ((n * ci - ct) / (n * ci + ct)) ** 2
    T = 0.5 * ((1 - rs) ** 2 + (1 - rp) ** 2)
    assert np.allclose(rw.direct_w[:, 0].sum(-1) / rb.direct_w[:, 0].sum(-1), T, rtol=5e-4)
    ref = render_analytic(sc, poses).power_w[:, 0]
    big = _big(ref)
    assert np.max(np.abs(rw.direct_w[:, 0] - ref)[big] / ref[big]) < 2e-3


def test_pads_in_the_diode_plane_match_the_pad_meshes(backend, random_poses):
    """The default pad finder (exact outline in the diode plane) against Mitsuba hitting the
    pad meshes, and both against quadrants worked out by hand, with a turned and shifted diode,
    a thick plate and a window."""
    import drjit as dr
    import mitsuba as mi

    from qadasim.engines.raytrace.direct import los, trace_direct
    from qadasim.engines.raytrace.receiver_mesh import build_receiver
    from qadasim.engines.raytrace.receiver_trace import NO_QUADRANT, trace_receiver
    from qadasim.engines.raytrace.scenes import receiver_scene

    rot, off = 20.0, (0.12, -0.07)
    sc = load_scene("aparicio2021").replace({"receiver.aperture.thickness_mm": 0.3, "receiver.aperture.offset_mm": list(off), "receiver.diode.rotation_deg": rot, "receiver.window": {"thickness_mm": 0.5, "refractive_index": 1.5}})
    rs = receiver_scene(build_receiver(sc.receiver))
    # vertical rays through the opening land at their own (x, y): quadrant by hand
    rng = np.random.default_rng(4)
    xy = rng.uniform(-1.2, 1.2, (4000, 2))
    o = mi.Point3f(mi.Float(xy[:, 0]), mi.Float(xy[:, 1]), mi.Float(np.full(len(xy), 1.0)))
    d = mi.Vector3f(0.0, 0.0, -1.0)
    c, s_ = math.cos(math.radians(rot)), math.sin(math.radians(rot))
    b = xy + np.array(off)
    x, y = c * b[:, 0] + s_ * b[:, 1], -s_ * b[:, 0] + c * b[:, 1]    # diode frame
    R, gap = sc.receiver.diode.diameter_mm / 2, sc.receiver.diode.gap_um * 1e-3
    on = (x**2 + y**2 <= R**2) & (np.abs(x) >= gap / 2) & (np.abs(y) >= gap / 2)
    want = np.where(on, np.select([(x > 0) & (y > 0), (x < 0) & (y > 0), (x < 0) & (y < 0)], [0, 1, 2], 3),
                    NO_QUADRANT)
    edge = np.abs(np.hypot(x, y) - R) < 2e-4                          # mesh arcs: sagitta ~1e-4 mm
    for pads in ("plane", "mesh"):
        q, w, *_ = trace_receiver(rs, o, d, mi.Bool(True), pads=pads)
        dr.eval(q, w)
        got = np.asarray(q)
        assert np.array_equal(got[~edge], want[~edge]), pads
        T = (1 - ((1.5 - 1) / 2.5) ** 2) ** 2                           # normal incidence, two faces
        assert np.allclose(np.asarray(w)[got < NO_QUADRANT], T, rtol=1e-5)
    # power per quadrant over many poses: same lattice, so only the outline differs
    poses = random_poses(30, seed=8)
    g = los(sc, poses)
    lit = (g.v[..., 2] > 1e-12) & (g.I > 0)
    a = trace_direct(rs, sc, g, lit, samples=16384, pads="plane").power_w
    m = trace_direct(rs, sc, g, lit, samples=16384, pads="mesh").power_w
    big = _big(m)
    assert big.sum() > 200
    assert np.max(np.abs(a - m)[big] / m[big]) < 5e-4


def test_housing_blocks_light_under_the_plate(backend):
    """Without the housing a steeply tilted receiver also collects light entering beside the
    diode, under the plate; with it, only the opening admits light (and matches the analytic)."""
    open_ = load_scene("aparicio2021").replace({"receiver.housing.enabled": False})
    closed = load_scene("aparicio2021")
    poses = np.array([[0.6, 0.6, 1.0, 0.0, 1.2, 0.0], [0.6, 0.6, 1.0, 0.0, 0.9, 0.0], [0.6, 0.6, 1.0, 0, 0.1, 0]])
    ro = render(open_, poses, engine="raytrace", samples=16384, source="parallel")
    rc = render(closed, poses, engine="raytrace", samples=16384, source="parallel")
    ref = render_analytic(closed, poses).power_w
    assert np.all(ro.direct_w >= rc.direct_w - 4 * np.hypot(ro.stderr_w, rc.stderr_w))
    assert rc.direct_w[0, 0].sum() == 0 < 1e-9 < ro.direct_w[0, 0].sum()   # leak at 69° incidence
    # none when nearly flat (equal to rounding: the side entry faces change the work split)
    assert np.allclose(ro.direct_w[2], rc.direct_w[2], rtol=1e-6, atol=0)
    big = _big(ref)
    assert np.max(np.abs(rc.direct_w - ref)[big] / ref[big]) < 3e-3


def test_status_codes_and_room_occlusion(backend, tmp_path, bundled_dict):
    import trimesh

    box = trimesh.creation.box(extents=(0.4, 0.4, 0.05))
    box.apply_translation((0.6, 0.6, 2.0))                       # a shelf under LED L1
    f = tmp_path / "shelf.ply"
    box.export(f)
    d = bundled_dict("aparicio2021-room")
    d["room"]["meshes"] = [{"file": str(f), "material": {"bsdf": "diffuse", "reflectance": 0.5}}]
    from qadasim.config import parse_scene

    sc = parse_scene(d)
    poses = np.array([[0.6, 0.6, 0.0, 0, 0, 0],                  # L1 occluded by the shelf
                      [0.0, 0.0, 0.5, math.pi * 0.75, 0, 0],     # upside down: LEDs behind
                      [0.0, 0.0, 0.5, 1.0, 0.0, 0.0]])           # tilted 57°: spots miss the diode
    r = render(sc, poses, engine="raytrace", bounces=0, samples=4096)
    a = render_analytic(sc, poses)
    assert r.status[0, 0] == 4 and np.all(r.direct_w[0, 0] == 0)
    assert np.all(r.status[0, 1:] == 0)
    assert np.all(r.status[1] == 1) and np.all(a.status[1] == 1)
    sure = (a.power_w[2].sum(-1) == 0) | (a.power_w[2].sum(-1) > 1e-3 * a.power_w[0].sum(-1).max())
    assert np.array_equal(r.status[2][sure], a.status[2][sure])
    assert 3 in r.status[2][sure]


@pytest.mark.slow
def test_fixed_seed_reproduces_exactly(backend, random_poses):
    sc = load_scene("aparicio2021-room")
    poses = random_poses(6, seed=2, z=0.3, xy=0.8)
    a = render(sc, poses, engine="raytrace", samples=2048, paths=128, bounces=2, seed=7)
    b = render(sc, poses, engine="raytrace", samples=2048, paths=128, bounces=2, seed=7)
    c = render(sc, poses, engine="raytrace", samples=2048, paths=128, bounces=2, seed=8)
    for k in ("power_w", "direct_w", "multipath_w", "stderr_w", "cir_w"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert not np.array_equal(a.multipath_w, c.multipath_w)
    assert a.rays_traced == b.rays_traced > 0


# --------------------------------------------------------------------------- multipath
@pytest.fixture(scope="module")
def room_run(backend):
    sc = load_scene("aparicio2021-room")
    # above the floor: the wall quadrature needs no surface close to the receiver
    poses = np.array([[0.3, -0.2, 0.5, 0.05, -0.1, 0.7], [-0.7, 0.5, 1.0, 0.2, 0.0, 2.0]])
    r = render(sc, poses, engine="raytrace", bounces=3, paths=16384, samples=4096, seed=1)
    return sc, poses, r


def test_first_bounce_matches_the_wall_quadrature(room_run, wall_sum):
    sc, poses, r = room_run
    for p, pose in enumerate(poses):
        ref = wall_sum(sc, pose)
        got = r.multipath_w[p, :, :, 0]
        se = r.multipath_stderr_w[p, :, :, 0]
        assert np.max(np.abs(got - ref) / ref) < 0.02
        assert np.sqrt(np.mean(((got - ref) / se) ** 2)) < 2.5      # consistent with the stated stderr


@pytest.mark.slow
def test_radiance_cache_agrees_with_path_tracing(backend, random_poses):
    """Bounces 2, 3 from the shared cache vs full path tracing (unbiased), same poses."""
    sc = load_scene("aparicio2021-room")
    poses = random_poses(12, seed=4, z=0.4, xy=0.8, tilt=0.1)
    a = render(sc, poses, engine="raytrace", bounces=3, paths=8192, samples=1024, multipath="path", seed=2)
    b = render(sc, poses, engine="raytrace", bounces=3, paths=8192, samples=1024, multipath="cache", seed=3)
    for k in (1, 2):                                    # all poses, LEDs, pads together
        pa, pb = a.multipath_w[..., k].sum(), b.multipath_w[..., k].sum()
        se = np.hypot(np.sqrt((a.multipath_stderr_w[..., k] ** 2).sum()),
                      np.sqrt((b.multipath_stderr_w[..., k] ** 2).sum()))
        assert abs(pa - pb) < max(4 * se, 5e-3 * pa), (k, pa, pb, se)
    # the cache cuts the variance of the higher bounces
    ra = a.multipath_stderr_w[..., 2] / a.multipath_w[..., 2]
    rb = b.multipath_stderr_w[..., 2] / b.multipath_w[..., 2]
    assert np.median(rb) < 0.5 * np.median(ra)


def test_cir_sums_to_the_power_and_starts_at_the_los_delay(room_run):
    sc, poses, r = room_run
    assert np.allclose(r.cir_w.sum(-1), r.power_w, rtol=1e-9, atol=1e-20)
    d = np.linalg.norm(sc.led_positions[None] - poses[:, None, :3], axis=-1)
    first = np.argmax(r.cir_w.sum(2) > 0, axis=-1)
    assert np.array_equal(first, np.floor(d / 299792458.0 / r.cir_bin_s).astype(int))
    assert r.multipath_w.shape == (2, 4, 4, 3)
    assert np.all(r.multipath_w > 0) and np.all(r.stderr_w > 0)


@pytest.mark.slow
def test_multipath_matches_mitsuba_path_integrator(backend, mitsuba_reference):
    """Independent reference for bounces 1, 2, 3: Mitsuba's ``path`` integrator with irradiance
    meters on the pads (LEDs as small Lambertian disc emitters, directly visible light hidden);
    bounce k = depth (k + 1) − depth k with common random numbers."""
    sc, pose, ref_mean, ref_se = mitsuba_reference(spp=1 << 19, reps=3)
    for mode in ("path", "cache"):
        r = render(sc, pose, engine="raytrace", bounces=3, paths=16384, seed=5, multipath=mode)
        assert r.diagnostics.multipath_mode == mode
        got = r.multipath_w[0].sum(0).T                 # (bounce, pad), summed over LEDs
        se = np.sqrt((r.multipath_stderr_w[0] ** 2).sum(0)).T
        rel = np.abs(got - ref_mean) / ref_mean
        tol = np.maximum(0.02, 3 * np.hypot(se, ref_se) / ref_mean)
        assert np.all(rel < tol), (mode, rel, tol)
        assert np.all(np.abs(got.sum(1) - ref_mean.sum(1)) / ref_mean.sum(1) < 0.02), mode  # per bounce


@pytest.mark.slow
def test_preview_writes_pngs(backend, tmp_path):
    from qadasim.engines.raytrace.irradiance_map import irradiance_map
    from qadasim.engines.raytrace.preview import room_image
    from qadasim.plots.render import diode_figure, room_figure
    from qadasim.report.preview import write_preview

    sc = load_scene("aparicio2021-room")
    pose = np.array([0.2, 0.1, 0.0, 0.1, 0.0, 0.3])
    img = room_image(sc, pose, width=96, height=72, spp=4)
    assert img.image.shape == (72, 96) and np.all(np.isfinite(img.image)) and img.image.max() > 0
    room_figure(img, sc.name).savefig(tmp_path / "room.png")
    diode_figure(irradiance_map(sc, pose, resolution=64, samples=1 << 14), pose).savefig(tmp_path / "diode.png")
    for f in (tmp_path / "room.png", tmp_path / "diode.png"):
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    files = write_preview(load_scene("aparicio2021"), np.zeros(6), tmp_path / "p", size=(96, 72), spp=4, map_samples=1 << 14)
    assert len(files) == 2 and all(f.exists() for f in files)


def test_irradiance_map_powers_match_the_engine(backend):
    from qadasim.engines.raytrace.irradiance_map import irradiance_map

    sc = load_scene("aparicio2021")
    pose = np.array([0.2, 0.1, 0.0, 0.1, 0.0, 0.3])
    m = irradiance_map(sc, pose, resolution=128, samples=1 << 16)
    r = render(sc, pose, engine="raytrace", samples=65536)
    assert np.allclose(m.power_w, r.direct_w[0], rtol=3e-3, atol=1e-12)
    px = (m.extent_mm[1] - m.extent_mm[0]) / 128 * 1e-3
    assert np.allclose(m.image_w_m2.sum((1, 2)) * px**2, r.direct_w[0].sum(-1), rtol=1e-2)   # gap light too


def test_mesh_apertures_round_and_chamfered(backend, lambertian):
    """Designer meshes (assets/apertures): the collected power is E × the opening's area."""
    poses = np.array([[0.6, 0.6, 0.0, 0, 0, 0], [0.3, 0.5, 0.0, 0.05, 0.0, 0.3]])
    for mesh, area in (("assets/apertures/round_d2p75_thin.ply", math.pi * 1.375e-3**2),
                       ("assets/apertures/chamfer_d2p4_d3p0_t0p3.ply", math.pi * 1.2e-3**2)):
        sc = load_scene("aparicio2021").replace({"receiver.aperture.shape": "mesh", "receiver.aperture.mesh": mesh, "receiver.diode.gap_um": 0.0})
        r = render(sc, poses, engine="raytrace", samples=65536)
        from qadasim.geometry import rotation_matrix

        for p, pose in enumerate(poses):
            R = rotation_matrix(*pose[3:])
            led = sc.leds[0]
            E = lambertian(led.position, led.power_w, led.pattern.order, pose[:3], R[:, 2])
            assert abs(r.direct_w[p, 0].sum() / (E * area) - 1) < 2e-3, mesh
