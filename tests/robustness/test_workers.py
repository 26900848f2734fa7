"""--workers bounded by this machine (issue 23.12): 2 per CPU of the process's affinity and what
the memory budget holds at ≈ 250 MiB each, one line otherwise, before any work."""
import os

import pytest

from qadasim.cli import main
from qadasim.config.resources import WORKER_BYTES, max_workers
from qadasim.errors import ResourceError
from qadasim.study import run_study


def test_max_workers_follows_affinity_and_memory(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2})
    monkeypatch.setenv("QADASIM_MEMORY_BYTES", str(100 * WORKER_BYTES))
    assert max_workers() == 6                          # 2 per CPU of 3
    monkeypatch.setenv("QADASIM_MEMORY_BYTES", str(int(4.5 * WORKER_BYTES)))
    assert max_workers() == 4                          # the memory holds 4
    monkeypatch.setenv("QADASIM_MEMORY_BYTES", "1000")
    assert max_workers() == 1                          # never below one: the run in process


def test_api_refuses_too_many_workers(tmp_path):
    with pytest.raises(ResourceError, match=r"workers: 1024 is more than this machine runs usefully"):
        run_study("quick", tmp_path / "s", workers=1024)
    assert not (tmp_path / "s").exists()               # refused before the folder is touched


@pytest.mark.parametrize("cmd", [["study", "quick", "--out", "{d}/s", "--workers", "1024"],
                                 ["reproduce", "aparicio2021", "--out", "{d}/r", "--workers", "1024", "--quick"]])
def test_cli_refuses_too_many_workers_in_one_line(cmd, tmp_path, capsys):
    assert main([c.format(d=tmp_path) for c in cmd]) != 0
    err = capsys.readouterr().err.strip()
    assert "workers: 1024 is more than" in err and "Traceback" not in err and len(err.splitlines()) == 1
    assert not any(tmp_path.iterdir())
