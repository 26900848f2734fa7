"""Write the bundled silicon PIN responsivity curve, assets/responsivity/si_pin.csv (``responsivity_curve
= "si-pin"``): a first-principles stand-in for the paper's QP50-6-18u-TO8 (a silicon PIN quadrant
diode), made without its datasheet (none could be fetched here).

    python scripts/si_responsivity.py        # rewrites the CSV (tests/config/test_spectrum.py checks it)

R(λ) = η(λ) · λ / 1239.84 nm · A/W (λ·q/(h·c): one electron per photon at η = 1), with the internal
collection of a p⁺ front layer over an absorbing region,

    η(λ) = T · [exp(−α(λ) x_dead) − exp(−α(λ) d)],

the light absorbed between the dead front layer (x_dead: carriers made there recombine at the
surface) and the collection depth d (depletion plus diffusion length; beyond it carriers are
lost), single pass (no back reflection), T the anti-reflection-coated front's transmittance,
taken as wavelength independent. α(λ) is crystalline silicon's absorption coefficient at 300 K
after Green (2008), "Self-consistent optical parameters of intrinsic silicon at 300 K including
temperature coefficients", Sol. Energy Mater. Sol. Cells 92, 1305–1310: the values in ALPHA_CM are
approximate (recalled to 2–3 figures, not copied from the paper's table), log-interpolated between
them.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent.parent / "assets" / "responsivity" / "si_pin.csv"

#: h·c/q [nm·A/W·...]: R = η λ / HC_Q_NM
HC_Q_NM = 1239.84198
#: assumptions (stated in the CSV header)
T_AR = 0.95          # front transmittance of an AR-coated diode [-]
X_DEAD_UM = 0.1      # dead p⁺ front layer [µm]
DEPTH_UM = 100.0     # collection depth: depletion + diffusion [µm]

#: α of crystalline Si at 300 K [1/cm], approximate values after Green (2008)
ALPHA_CM = {
    300: 1.73e6, 350: 1.04e6, 400: 9.5e4, 450: 2.55e4, 500: 1.11e4, 550: 6.4e3, 600: 4.14e3,
    650: 2.81e3, 700: 1.90e3, 750: 1.30e3, 800: 8.5e2, 850: 5.35e2, 900: 3.06e2, 950: 1.57e2,
    1000: 6.4e1, 1050: 1.63e1, 1100: 3.5, 1150: 2.7e-1, 1200: 2.2e-2,
}


def alpha_cm(nm: np.ndarray) -> np.ndarray:
    """α [1/cm] at ``nm``, log-linear between the tabulated values."""
    x = np.array(sorted(ALPHA_CM), float)
    return np.exp(np.interp(nm, x, np.log([ALPHA_CM[int(k)] for k in x])))


def responsivity(nm: np.ndarray) -> np.ndarray:
    """R(λ) [A/W] (module docstring)."""
    a = alpha_cm(nm) * 1e2                                   # [1/m]
    eta = T_AR * (np.exp(-a * X_DEAD_UM * 1e-6) - np.exp(-a * DEPTH_UM * 1e-6))
    return eta * nm / HC_Q_NM


def text() -> str:
    nm = np.arange(300, 1201, 10, dtype=float)
    r = responsivity(nm)
    head = [
        "# Silicon PIN photodiode responsivity, a physics model standing in for the QP50-6-18u-TO8 class",
        "# (the seed paper's quadrant diode; its datasheet was not available: this is NOT datasheet data).",
        "# R(nm) = eta * nm / 1239.84 A/W, eta = T * (exp(-alpha x_dead) - exp(-alpha d)):",
        f"#   T = {T_AR} (AR-coated front, wavelength independent: assumption),",
        f"#   x_dead = {X_DEAD_UM} um (dead p+ front layer: assumption),",
        f"#   d = {DEPTH_UM:g} um (collection depth, depletion + diffusion: assumption; gives ~0.6 A/W at 940 nm),",
        "#   single pass, no back reflection (assumption);",
        "#   alpha: crystalline Si at 300 K, approximate values after M. A. Green, Sol. Energy Mater.",
        "#   Sol. Cells 92, 1305 (2008), log-interpolated. Every point is below the quantum limit nm/1239.84.",
        "# Written by scripts/si_responsivity.py.",
        "nm,a_per_w",
    ]
    return "\n".join(head + [f"{int(x)},{y:.5f}" for x, y in zip(nm, r)]) + "\n"


if __name__ == "__main__":
    OUT.write_text(text())
    for x in (850, 880, 940):
        print(f"R({x} nm) = {responsivity(np.array([float(x)]))[0]:.4f} A/W")
    sys.exit(0)
