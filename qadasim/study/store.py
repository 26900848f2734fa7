"""Results store: one Parquet file per finished chunk, merged into ``results.parquet``.

Layout of a study directory::

    DIR/study.json            manifest: study fingerprint, chunk count, package version
    DIR/chunks/c00012.parquet one finished chunk (written to a temp file, then renamed: a file with
                              this name is always complete; partial ``*.tmp`` files are discarded)
    DIR/results.parquet       all chunks in order, with the study, the resolved scene, the package
                              version and the seed embedded as schema metadata

Columns (one row per pose × noise level × algorithm × realization; angles in degrees, errors are
estimate − truth, NaN where ``ok`` is false):

``pose_id, x_true_m, y_true_m, z_true_m, alpha_true_deg, beta_true_deg, gamma_true_deg, snr_db,
algorithm, realization, x_m, y_m, z_m, alpha_deg, beta_deg, gamma_deg, err_x_m, err_y_m, err_z_m,
err_alpha_deg, err_beta_deg, err_gamma_deg, err_position_m, err_rotation_deg, ok, reason,
n_detected, clipped, gain_v_per_a, difference_gain, adc_utilisation``

``gain_v_per_a`` and ``difference_gain`` are the front end's gains (chosen from the scene with
``signal.gain = "auto"``), ``adc_utilisation`` the pose's largest noise-free sample over the ADC's
half range (also with the ADC off, when it is not modelled), ``clipped`` whether the realization's record clipped.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["chunk_path", "write_chunk", "finished_chunks", "merge", "read_results", "read_metadata"]


def chunk_path(out: Path, idx: int) -> Path:
    return Path(out) / "chunks" / f"c{idx:05d}.parquet"


def write_chunk(out: Path, idx: int, columns: dict[str, np.ndarray]) -> Path:
    """Write one chunk atomically (temp file + rename)."""
    path = chunk_path(out, idx)
    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.table({k: pa.array(v) for k, v in columns.items()})
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def finished_chunks(out: Path) -> set[int]:
    """Indices of chunks with a complete, readable file; stray temp files are removed."""
    d = Path(out) / "chunks"
    if not d.is_dir():
        return set()
    for t in d.glob("*.tmp"):
        t.unlink(missing_ok=True)
    done = set()
    for p in d.glob("c*.parquet"):
        try:
            pq.read_metadata(p)
        except Exception:  # unreadable footer: not finished
            p.unlink(missing_ok=True)
            continue
        done.add(int(p.stem[1:]))
    return done


def merge(out: Path, n_chunks: int, metadata: dict[str, str]) -> Path:
    tables = [pq.read_table(chunk_path(out, i)) for i in range(n_chunks)]
    table = pa.concat_tables(tables)
    table = table.replace_schema_metadata({k.encode(): v.encode() for k, v in metadata.items()})
    path = Path(out) / "results.parquet"
    tmp = path.with_suffix(".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def read_results(out: Path) -> pa.Table:
    return pq.read_table(Path(out) / "results.parquet")


def read_metadata(out: Path) -> dict[str, str]:
    md = pq.read_schema(Path(out) / "results.parquet").metadata or {}
    return {k.decode(): v.decode() for k, v in md.items()}


def write_manifest(out: Path, manifest: dict) -> None:
    p = Path(out) / "study.json"
    tmp = p.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=2))
    os.replace(tmp, p)
