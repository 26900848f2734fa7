"""Run vlc-rm (Barry's recursive model) on one room, in vlc-rm's own virtual environment.

    <vlc-rm venv>/bin/python vlcrm_run.py CONFIG.json  → JSON on stdout

CONFIG: size [m], led [x, y, z] (pointing down), m (Lambertian order), pd [x, y, z] (facing up),
area [m²], fov [deg, < 90], rho {ceiling, floor, walls}, orders, resolution [m]. Output: the DC
gain per order 0..orders (for 1 W) and the seconds spent in vlc-rm's channel computation.
Peak memory is measured by the caller (this is one process per run).
"""
import json
import sys
import time

import numpy as np
from vlc_rm.indoorenv import Indoorenv
from vlc_rm.photodetector import Photodetector
from vlc_rm.recursivemodel import Recursivemodel
from vlc_rm.transmitter import Transmitter

cfg = json.loads(open(sys.argv[1]).read())
rho = cfg["rho"]
r3 = lambda v: [float(v)] * 3                  # vlc-rm's reflectances are per colour channel (3)
t0 = time.perf_counter()
tx = Transmitter("led", position=cfg["led"], normal=[0, 0, -1], wavelengths=[650, 530, 430], fwhm=[20, 12, 20],
                 mlambert=cfg["m"], luminous_flux=1)
pd = Photodetector("pd", position=cfg["pd"], normal=[0, 0, 1], area=cfg["area"], fov=cfg["fov"], sensor="S10917-35GT")
room = Indoorenv("room", size=cfg["size"], resolution=cfg["resolution"], ceiling=r3(rho["ceiling"]),
                 west=r3(rho["walls"]), north=r3(rho["walls"]), east=r3(rho["walls"]), south=r3(rho["walls"]),
                 floor=r3(rho["floor"]), no_reflections=cfg["orders"])
room.create_environment(tx, pd, mode="new")
model = Recursivemodel("model", tx, pd, room)
t1 = time.perf_counter()
model._compute_cir()
model._compute_dcgain()
t2 = time.perf_counter()
print(json.dumps({"h": np.asarray(model.h_dcgain, float)[:, 0].tolist(), "setup_s": t1 - t0, "channel_s": t2 - t1,
                  "total_s": t2 - t0, "points": int(room.no_points)}))
