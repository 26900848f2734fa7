"""Room calibration with the truth rendered from other probes (seed 1) than the model's (seed 0):
the model shares none of the truth's Monte Carlo error, so the fit sees the probes' own error.

    PYTHONPATH=. python scripts/roomcal_seed_check.py [default|medium]
"""
import sys

import numpy as np

import qadasim as q
from qadasim.analysis.calibration import simulate_room_calibration

OPTIONS = {"default": {}, "medium": dict(probe_step_m=0.25, directions=48, degree=12, replicas=2)}
M = OPTIONS[sys.argv[1] if len(sys.argv) > 1 else "medium"]
sc = q.load_scene("aparicio2021-room")
for snr in (None, 30):
    r = simulate_room_calibration(sc, 20, seed=0, snr_db=snr, start_offset=0.2, options=M, truth_options=M | {"seed": 1})
    f = r.fit
    print(f"snr {snr}: ρ {np.round(f.rho, 4).tolist()} ± {np.round(f.stderr, 4).tolist()} (truth {list(r.truth)}), "
          f"error {np.round(f.rho - r.truth, 4).tolist()}, χ²/dof {f.chi2:.4g}/{f.dof} (p {f.p_value:.2g}), "
          f"residual RMS {f.rms:.2e}, {f.time_s:.0f} s", flush=True)
