"""An SNR whose 10^(SNR/10) overflows or vanishes in float64 is refused where it enters, naming it
(was an OverflowError at 1e6 dB, a divide-by-zero warning and a misleading gain error at −1e6 dB)."""
import math

import pytest

from qadasim.cli import main
from qadasim.config.types import SNR_DB_RANGE


def test_the_range_is_representable_and_its_outside_is_not():
    lo, hi = SNR_DB_RANGE
    assert 0 < 10 ** (lo / 10) and math.isfinite(10 ** (hi / 10))      # inside: normal floats
    with pytest.raises(OverflowError):
        10.0 ** (1e6 / 10)                                                # what 1e6 dB did


@pytest.mark.parametrize("snr", ["1e6", "-1e6", "400.5", "-100.5"])
def test_estimate_refuses_an_snr_out_of_range(snr, capsys):
    assert main(["estimate", "aparicio2021", "--pose", "0.3", "0.2", "0", "0", "0", "0", "--snr-db", snr,
                 "--realizations", "2"]) == 2
    err = capsys.readouterr().err
    assert "snr_db" in err and err.count("\n") == 1


def test_a_study_and_a_scene_refuse_it_too(tmp_path, capsys):
    (tmp_path / "s.toml").write_text('name = "x"\nscene = "aparicio2021"\n[poses]\npoints_m = [[0, 0, 0]]\n'
                                     '[noise]\nmode = "snr"\nsnr_db = [10.0, 1e6]\n')
    assert main(["study", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "noise.snr_db[1]" in capsys.readouterr().err and not (tmp_path / "o").exists()
    (tmp_path / "sc.toml").write_text('name = "x"\n[[leds]]\nid = "A"\nposition_m = [0, 0, 3]\ncode = 0\n'
                                      '[signal.noise]\nsnr_db = -1e6\n')
    assert main(["scene", str(tmp_path / "sc.toml")]) == 2
    assert "signal.noise.snr_db" in capsys.readouterr().err


def test_the_edges_of_the_range_run(capsys):
    for snr in ("400", "-100"):
        assert main(["estimate", "aparicio2021", "--pose", "0.3", "0.2", "0", "0", "0", "0", "--snr-db", snr,
                     "--realizations", "2", "--json"]) == 0
        capsys.readouterr()
