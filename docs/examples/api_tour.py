"""A worked tour of qadasim's Python API (run: ``python docs/examples/api_tour.py [OUT_DIR]``).

Notebook-style: each block is one step, printing what an engineer would look at. CI runs it
(tests/test_api_tour.py). It takes a few seconds and writes its files into OUT_DIR (default: a
temporary folder).
"""
# %% 0. set-up
import sys
import tempfile
from pathlib import Path

import numpy as np

import qadasim as q
from qadasim.channel import ChannelResponse
from qadasim.config import REPO_ROOT
from qadasim.pipeline import estimate
from qadasim.report.export import read_response, write_response
from qadasim.study import load_study, run_study
from qadasim.study.store import read_dataframe, to_xarray

out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="qadasim-tour-"))
out.mkdir(parents=True, exist_ok=True)

# %% 1. a scene, and variants with the TOML's own (unit-suffixed) keys
scene = q.load_scene("aparicio2021")
wider = scene.replace("receiver.aperture.side_mm", 3.0)
round_hole = scene.replace({"receiver.aperture.shape": "round", "receiver.aperture.diameter_mm": 2.75})
print("aperture sides [m]:", scene.receiver.aperture.side, wider.receiver.aperture.side)

# %% 2. render: power per pose, LED and quadrant; as pandas and xarray
poses = np.array([[0.5, 0.5, 0.0, 0.0, 0.0, np.radians(30)],     # x, y, z [m], α, β, γ [rad]
                  [-0.3, 0.2, 0.0, 0.0, 0.0, 0.0]])
resp = q.render(scene, poses)
df = resp.to_dataframe()                    # rows (pose, led, quadrant); units in df.attrs["units"]
ds = resp.to_xarray()                       # dims pose, led, quadrant; pose coordinates x … gamma
print(df[["power_w", "status"]].head(4))
print("total power at pose 0 [W]:", float(ds["power_w"].sel(pose=0).sum()))
assert np.array_equal(ChannelResponse.from_xarray(ds).power_w, resp.power_w)

# %% 3. export for MATLAB and HDF5, and read it back
for f in (out / "render.mat", out / "render.h5"):
    write_response(resp, f)
    assert np.array_equal(read_response(f).power_w, resp.power_w)
print("exported:", sorted(p.name for p in out.glob("render.*")))

# %% 4. a photometric LED file (IES LM-63) instead of a Lambertian
ies = scene.replace({f"leds[{k}].pattern": {"type": "table", "file": str(REPO_ROOT / "assets/patterns/ir_led_850nm_elliptical.ies")}
                     for k in range(len(scene.leds))})
r_ies = q.render(ies, poses)
print("power with the elliptical IES beam / Lambertian:", float(r_ies.power_w.sum() / resp.power_w.sum()))

# %% 5. end to end with noise, as a table
est = estimate(scene, poses, realizations=20, snr_db=20, algorithm="lm", seed=1)
edf = est.to_dataframe()                    # rows (pose, realization): truth, estimate, err_*, ok, reason
print(edf.groupby(level="pose")["err_position"].apply(lambda e: float(np.sqrt(np.mean(e**2)))).rename("RMSE [m]"))

# %% 6. the round hole, judged with its own exact inverse
loc_eq3 = q.locate(round_hole, poses, algorithm="lm", inverse="eq3")
loc_exact = q.locate(round_hole, poses, algorithm="lm", inverse="exact")
print("round hole, position error [m]: eq. 3", np.round(loc_eq3.errors["position"][:, 0], 4),
      "exact inverse", np.round(loc_exact.errors["position"][:, 0], 12))

# %% 7. a small study, read back as a DataFrame and an xarray Dataset
study = out / "tour.toml"
study.write_text('name = "tour"\nscene = "aparicio2021"\nrealizations = 3\nalgorithms = ["ippe"]\nseed = 0\n'
                 "chunk_poses = 9\n[poses]\npoints_m = [[0, 0, 0], [0.5, 0.5, 0], [1, 1, 0]]\ngamma_deg = [0, 120]\n"
                 '[noise]\nmode = "snr"\nsnr_db = [20.0]\n')
st, _, text, path = load_study(str(study))
run_study(st, out / "tour", study_text=text, base_dir=path.parent)
table = read_dataframe(out / "tour")        # one row per pose × SNR × algorithm × realization
print(table[["pose_id", "gamma_true_deg", "err_position_m", "ok"]].head(), "\nunits:", table.attrs["units"]["err_x_m"])
print(to_xarray(table)["err_position_m"].dims)
print("tour done:", out)
