"""Runaway grid and probe options are refused before any work, in one line naming the option, the
estimate and how to lower it (issue 23.4): ``channel --step 1e-5`` tried to allocate 298 GiB and
``--step 0.0015`` ran on; ``probes build --probe-step-m 0.01`` or ``--degree 32 --directions 1024``
ran past 100 s with no estimate."""
import time

import pytest

from qadasim.config import load_scene
from qadasim.engines import engine_options
from qadasim.engines.limits import MAX_PROBE_WORK, check_probes, probe_cost
from qadasim.errors import ResourceError

from robustkit import assert_one_line_error


@pytest.mark.parametrize("step", ["1e-5", "0.0015", "1e-320"])
def test_channel_step_beyond_the_grid_bound(cli, tmp_path, step):
    t0 = time.perf_counter()
    res = cli("channel", "aparicio2021-room", "--step", step, "--out", tmp_path / "c")
    assert_one_line_error(res, "channel", "--step", "grid points", "1,000,000", "use a step of at least 0.0021 m")
    assert time.perf_counter() - t0 < 10 and not (tmp_path / "c" / "channel.json").exists()


@pytest.mark.parametrize("flags, needle", [
    (["--probe-step-m", "0.01"], "42,025 points"),
    (["--degree", "32", "--directions", "1024"], "2,097,152 directions"),
])
@pytest.mark.parametrize("cmd", ["probes", "render"])
def test_probes_beyond_the_work_bound(cli, tmp_path, flags, needle, cmd):
    t0 = time.perf_counter()
    argv = (["probes", "build", "aparicio2021-room", "--out", tmp_path / "p.npz"] if cmd == "probes" else
            ["render", "aparicio2021-room", "--engine", "hybrid", "--pose", 0, 0, 0, 0, 0, 0])
    res = cli(*argv, *flags)
    assert_one_line_error(res, cmd, "probe_step_m/degree/directions", needle, "samples", "bound of 1e+10",
                          "raise --probe-step-m", "--directions")
    assert time.perf_counter() - t0 < 10 and not (tmp_path / "p.npz").exists()


def test_default_probes_are_well_within_the_bound():
    sc = load_scene("aparicio2021-room")
    c = probe_cost(sc, engine_options("hybrid"), 1)
    assert c["points"] == 625                                  # what a build of the defaults reports
    assert 10 * c["work"] < MAX_PROBE_WORK
    check_probes(sc, engine_options("hybrid"), 8)              # 8 planes of the defaults still go
    with pytest.raises(ResourceError, match="probe_step_m"):
        check_probes(sc, engine_options("hybrid", probe_step_m=1e-9), 1)


# ------------------------------------------------------------------ design: its Monte Carlo work (issue 23.4)
@pytest.mark.parametrize("argv, needle", [
    (["--vary", "aperture.side=2..4mm", "--vary", "aperture.height=1.5..3.5mm", "--steps", "41", "--realizations",
      "100"], "1681 designs × 1323 Monte Carlo poses × 100 realizations"),
    (["--vary", "aperture.side=2..4mm", "--steps", "2", "--realizations", "2000"], "one design's Monte Carlo"),
])
def test_design_monte_carlo_bound_before_work(cli, tmp_path, argv, needle):
    out = tmp_path / "d"
    assert_one_line_error(cli("design", "aparicio2021", *argv, "--out", out), "design", "--realizations", needle)
    assert not out.exists()


def test_design_bound_in_the_api():
    from qadasim.analysis.design import DesignOptions, check_design, parse_vary

    opts = DesignOptions(vary=[parse_vary("aperture.side=2..4mm")], steps=41, realizations=10_000)
    with pytest.raises(ResourceError, match="realizations: 41 designs"):
        check_design(load_scene("aparicio2021"), opts)
    check_design(load_scene("aparicio2021"), opts.model_copy(update={"realizations": 5}))
