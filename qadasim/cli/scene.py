"""``qadasim scene``: validate a scene and print it (resolved, SI), or the scene file's reference."""
from __future__ import annotations

from .common import add_subcommand, dump, plain

__all__ = ["add_commands"]


def _material(m) -> str:
    return f"{m.bsdf} ρ {plain(m.reflectance)}" + (f", roughness {plain(m.roughness)}" if m.bsdf.startswith("rough") else "")


def _spectrum(sp) -> str:
    if sp is None:
        return "line"
    if sp.type == "gaussian":
        return f"gaussian FWHM {plain(sp.fwhm_nm)} nm" + (f" at {plain(sp.peak_nm)} nm" if sp.peak_nm is not None else "")
    return f"flat {plain(sp.low_nm)}–{plain(sp.high_nm)} nm" if sp.type == "flat" else f"table {sp.file}"


def _responsivity(sc, d) -> str:
    """The diode's responsivity in words: its number, or its curve."""
    if d.responsivity_curve is None:
        return f"{plain(d.responsivity_a_per_w)} A/W"
    return f"responsivity curve {d.responsivity_curve} (ambient {plain(sc.ambient_responsivity, 4)} A/W)"


def _lines(sc) -> list[str]:
    """The scene in words: room and furniture, LEDs, receiver, calibration, noise."""
    from ..config import QADA

    out = [f"{sc.name}: {sc.description}"]
    room = sc.room
    if room is None:
        out.append("  room: none (free space: no reflections)")
    elif room.kind == "xml":
        out.append(f"  room: Mitsuba scene {room.xml}")
    else:
        m = room.materials
        out.append(f"  room: box {' × '.join(plain(v) for v in room.size_m)} m centred at "
                   f"({plain(room.center_m[0])}, {plain(room.center_m[1])}) m; walls {_material(m.walls)}, ceiling "
                   f"{_material(m.ceiling)}, floor {_material(m.floor)}")
    for k, mesh in enumerate(room.meshes if room is not None else []):
        lo, hi = mesh.bounds()
        out.append(f"  furniture {k}: {mesh.file} ({_material(mesh.material)}), spans "
                   f"[{', '.join(plain(v, 4) for v in lo)}] … [{', '.join(plain(v, 4) for v in hi)}] m")
    for k, b in enumerate(room.boxes if room is not None else []):
        out.append(f"  box {k}{' ' + repr(b.name) if b.name else ''}: {' × '.join(plain(v) for v in b.size_m)} m "
                   f"centred at ({', '.join(plain(v) for v in b.center_m)}) m, turned {plain(b.yaw_deg)}° "
                   f"({_material(b.material)})")
    for k, f in enumerate(room.surfaces if room is not None else []):
        out.append(f"  surface {k}{' ' + repr(f.name) if f.name else ''}: {' × '.join(plain(v) for v in f.size_m)} m "
                   f"on {f.face} centred at ({', '.join(plain(v) for v in f.center_m)}) m ({_material(f.material)})")
    curve = (sc.receiver.diode if isinstance(sc.receiver, QADA) else sc.receiver).responsivity_curve
    for led, resp in zip(sc.leds, sc.led_responsivity):
        pat = (f"lambertian Φ½ {plain(led.pattern.half_angle_deg)}°" if led.pattern.type == "lambertian"
               else f"table {led.pattern.file}")
        light = f" ({_spectrum(led.spectrum)}, {plain(float(resp), 4)} A/W)" if curve is not None else ""
        out.append(f"  LED {led.id}: ({', '.join(plain(v) for v in led.position_m)}) m, {plain(led.power_w)} W, {pat}, "
                   f"{plain(led.wavelength_nm)} nm{light}, code {led.code}")
    r = sc.receiver
    if isinstance(r, QADA):
        a, d = r.aperture, r.diode
        size = f"side {plain(a.side_mm)} mm" if a.shape == "square" else f"{a.size_key.replace('_mm', '')} " \
            f"{plain(getattr(a, a.size_key) or a.side * 1e3)} mm"
        out.append(f"  receiver: QADA, {a.shape} hole ({size}, eq.-(3) side {plain(a.eq3_side * 1e3, 4)} mm) at "
                   f"h = {plain(a.height_mm)} mm, plate {plain(a.thickness_mm)} mm thick; diode Ø {plain(d.diameter_mm)} "
                   f"mm, gap {plain(d.gap_um)} µm, {_responsivity(sc, d)}"
                   + ("; window " + plain(r.window.thickness_mm) + " mm" if r.window else "")
                   + (f"; hood {plain(r.hood.height_mm)} mm" if r.hood.enabled else ""))
        c = sc.calibration
        how = "from the aperture" if c.derived else "given"
        out.append(f"  calibration ({how}{': ' + ', '.join(c.derived) if c.derived else ''}): l = {plain(c.side_mm, 4)} "
                   f"mm, h_ap = {plain(c.height_mm, 4)} mm, λ = {plain(c.focal_scale)}, δ = {plain(c.skew_rad)} rad, "
                   f"centre ({plain(c.center_mm[0])}, {plain(c.center_mm[1])}) mm")
    else:
        out.append(f"  receiver: bare photodiode, {plain(r.area_mm2)} mm², FoV {plain(r.fov_deg)}°, {_responsivity(sc, r)}")
    n = sc.signal.noise
    noise = (f"SNR {plain(n.snr_db)} dB ({n.snr_reference})" if n.mode == "snr" else
             f"physical, ambient {plain(n.ambient_w_m2)} W/m²" if n.mode == "physical" else "none")
    out.append(f"  signal: {sc.signal.code.family} {sc.signal.code.length}, noise {noise}")
    out.append("  (--json: the fully resolved scene in SI units; --reference: every key of a scene file)")
    return out


def cmd_scene(args):
    if args.reference:
        from ..config.reference import scene_reference

        print(scene_reference(), end="")
        return
    if args.scene is None:
        from .common import CLIError

        raise CLIError("give a SCENE (or --reference)")
    from ..config import load_scene, scene_to_si

    sc = load_scene(args.scene)
    if args.json:
        dump(scene_to_si(sc))
        return
    print("\n".join(_lines(sc)))


def add_commands(sub) -> None:
    """Register ``scene``."""
    p = add_subcommand(sub, "scene", ["qadasim scene aparicio2021", "qadasim scene my_room.toml --json > resolved.json",
                                      "qadasim scene --reference > scene.md"])
    p.add_argument("scene", nargs="?", help="scene TOML, or a bundled name (aparicio2021, aparicio2021-room, "
                                            "aparicio2021-experiment, …)")
    p.add_argument("--json", action="store_true", help="print the fully resolved scene in SI units as JSON")
    p.add_argument("--reference", action="store_true", help="print the scene file's reference (every key, its unit, "
                   "default and meaning; docs/scene.md)")
    p.set_defaults(func=cmd_scene)
