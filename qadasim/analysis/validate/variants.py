"""Scene variants of the validation, made with :meth:`~qadasim.config.Scene.replace` and the TOML's
own keys: the ideal receiver (eq. 3 exact), the law receiver, one factor at a time, the narrow
LED pattern."""
from __future__ import annotations

from typing import Any

from ...config import Scene
from ...sensor.laws import BIG_DIODE_MM
from .options import ValidateOptions

__all__ = ["ideal_receiver", "law_receiver", "free_space", "narrow_leds", "effect_variants"]


def ideal_receiver() -> dict[str, Any]:
    """Updates that make eq. 3 exact: thin plate, no gap, no window, an unclipping disc.

    The housing is disabled (the analytic model ignores it; the ideal variant is analytic-only)."""
    return {"receiver.diode.gap_um": 0.0, "receiver.diode.diameter_mm": BIG_DIODE_MM,
            "receiver.aperture.thickness_mm": 0.0, "receiver.window": None, "receiver.housing.enabled": False}


def law_receiver() -> dict[str, Any]:
    """The scene's diode and aperture reduced to a thin, windowless plate (gap and disc kept)."""
    return {"receiver.aperture.thickness_mm": 0.0, "receiver.window": None}


def free_space() -> dict[str, Any]:
    """No room."""
    return {"room": None}


def narrow_leds(scene: Scene, half_deg: float) -> list[dict]:
    """The scene's LEDs with a Lambertian pattern of half-power half angle ``half_deg`` [deg]."""
    leds = [led.model_dump(mode="json") for led in scene.leds]
    for led in leds:
        led["pattern"] = {"type": "lambertian", "half_angle_deg": half_deg}
    return leds


def effect_variants(scene: Scene, opts: ValidateOptions) -> dict[str, tuple[Scene, str]]:
    """One-factor-at-a-time variants: name → (scene, description). All analytic-engine scenes in
    free space; the factor's value is the scene's own when it has one, else the option's."""
    rcv = scene.receiver
    ideal = scene.replace(ideal_receiver() | free_space() | {"name": f"{scene.name}-ideal"})
    g_um = rcv.diode.gap_um or 42.0
    T = rcv.aperture.thickness_mm or opts.thickness_mm
    win = (rcv.window.model_dump(mode="json") if rcv.window is not None
           else {"thickness_mm": opts.window_mm, "refractive_index": opts.window_index, "fresnel": True})
    D = rcv.diode.diameter_mm
    out = {"ideal": (ideal, "thin plate, no gap, no window, unclipping disc (eq. 3 exact)")}

    def add(key, upd, desc):
        out[key] = (scene.replace(ideal_receiver() | upd | free_space() | {"name": f"{scene.name}-{key}"}), desc)

    add("gap", {"receiver.diode.gap_um": g_um}, f"dead gap g = {g_um:g} µm")
    add("thickness", {"receiver.aperture.thickness_mm": T}, f"plate thickness T = {T:g} mm")
    add("window", {"receiver.window": win},
        f"window t_w = {win['thickness_mm']:g} mm, n = {win['refractive_index']:g}")
    add("disc edge", {"receiver.diode.diameter_mm": D}, f"diode diameter {D:g} mm (the scene's)")
    if opts.small_diode_mm and abs(opts.small_diode_mm - D) > 1e-9:
        add("disc edge (small diode)", {"receiver.diode.diameter_mm": opts.small_diode_mm},
            f"diode diameter {opts.small_diode_mm:g} mm (stress case)")
    add("LED pattern", {"leds": narrow_leds(scene, opts.pattern_half_deg)},
        f"Lambertian half angle {opts.pattern_half_deg:g}° (free space)")
    out["as built"] = (scene.replace(free_space() | {"name": f"{scene.name}-asbuilt"}),
                       "the scene's receiver with every factor at once (free space)")
    return out
