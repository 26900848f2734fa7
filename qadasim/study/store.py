"""Results store: one Parquet file per finished chunk, merged into ``results.parquet``.

Layout of a study directory::

    DIR/study.json            manifest: the study's identity (fingerprint and its parts: the study,
                              the resolved scene, the content hash of every file the scene names,
                              the package version), chunk count
    DIR/.lock                 held while a process runs the study: pid, host, start time
    DIR/chunks/c00012.parquet one finished chunk (written to a temp file, then renamed: a file with
                              this name is always complete; partial ``*.tmp`` files are discarded);
                              its schema metadata holds its index, the study's fingerprint and a
                              sha256 of its table (:func:`table_digest`), checked by content on resume
    DIR/results.parquet       all chunks in order, with the study, the resolved scene, the package
                              version and the seed embedded as schema metadata

Columns (one row per pose × noise level × algorithm × realization; angles in degrees, errors are
estimate − truth, NaN where ``ok`` is false):

``pose_id, x_true_m, y_true_m, z_true_m, alpha_true_deg, beta_true_deg, gamma_true_deg, snr_db,
algorithm, realization, x_m, y_m, z_m, alpha_deg, beta_deg, gamma_deg, err_x_m, err_y_m, err_z_m,
err_alpha_deg, err_beta_deg, err_gamma_deg, err_position_m, err_rotation_deg, ok, reason,
n_detected, n_nonlinear, n_missed, n_clipped, n_saturated, clipped, gain_v_per_a, difference_gain,
adc_utilisation, reflected_over_direct``

Per row, the LEDs: ``n_detected`` detected by the matched filter, ``n_nonlinear`` seen but outside
the receiver's linear range at the true pose (a saturated quadrant pair or the diode's edge:
:func:`qadasim.pipeline.linear_leds`; −1: not known, a mesh hole has no outline), ``n_missed`` rendered but not detected, ``n_clipped``
refused because the ADC clipped their record, ``n_saturated`` lost to a TIA or stage on its rail
(``signal.hardware``; 0 on the ideal receiver); ``reflected_over_direct`` the reflected light on the
receiver over its direct light at the pose (all LEDs seen; 0 with a line-of-sight engine).

``gain_v_per_a`` and ``difference_gain`` are the front end's gains (chosen from the scene with
``signal.gain = "auto"``), ``adc_utilisation`` the pose's largest noise-free sample over the ADC's
half range (also with the ADC off, when it is not modelled), ``clipped`` whether the realization's record clipped.
"""
from __future__ import annotations

import hashlib
import json
import os
import socket
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import QadasimWarning, StudyError

__all__ = ["chunk_path", "write_chunk", "finished_chunks", "table_digest", "ChunkWarning", "merge", "read_results", "read_metadata", "COLUMNS",
           "check_results", "read_manifest", "write_manifest", "acquire_lock", "release_lock", "LOCK", "read_dataframe",
           "to_xarray", "UNITS", "DIMS"]

#: the columns of ``results.parquet``, in order
COLUMNS = ("pose_id x_true_m y_true_m z_true_m alpha_true_deg beta_true_deg gamma_true_deg snr_db algorithm "
           "realization x_m y_m z_m alpha_deg beta_deg gamma_deg err_x_m err_y_m err_z_m err_alpha_deg "
           "err_beta_deg err_gamma_deg err_position_m err_rotation_deg ok reason n_detected n_nonlinear n_missed "
           "n_clipped n_saturated clipped reflected_over_direct").split()
#: the columns a table must have to be read (tables written before n_nonlinear, n_missed,
#: n_clipped and n_saturated existed still are)
REQUIRED = tuple(c for c in COLUMNS if c not in ("n_nonlinear", "n_missed", "n_clipped", "n_saturated",
                                                 "reflected_over_direct"))
LOCK = ".lock"


def chunk_path(out: Path, idx: int) -> Path:
    return Path(out) / "chunks" / f"c{idx:05d}.parquet"


#: schema metadata keys of a chunk file: its index, the study's fingerprint, the sha256 of its table
CHUNK_KEYS = (b"qadasim_chunk", b"qadasim_fingerprint", b"qadasim_sha256")


class ChunkWarning(QadasimWarning):
    """Chunk files of a resumed study that fail their check and are computed again."""


def table_digest(table: pa.Table) -> str:
    """sha256 of a table's content (column names, types, values; not its schema metadata), the
    same for the table written and the table read back from Parquet."""
    h = hashlib.sha256()
    for name, col in zip(table.column_names, table.columns):
        h.update(f"{name}\0{col.type}\0{len(col)}\0{col.null_count}\0".encode())
        if pa.types.is_floating(col.type) or pa.types.is_integer(col.type) or pa.types.is_boolean(col.type):
            a = col.to_numpy() if col.null_count == 0 else np.asarray(col.to_pylist(), dtype=object)
            h.update(np.ascontiguousarray(a).tobytes() if a.dtype != object else json.dumps(a.tolist()).encode())
        else:
            h.update(json.dumps(col.to_pylist(), default=str).encode())
    return h.hexdigest()


def write_chunk(out: Path, idx: int, columns: dict[str, np.ndarray], fingerprint: str = "") -> Path:
    """Write one chunk atomically (temp file + rename), with its index, the study's ``fingerprint``
    and its table's :func:`table_digest` in the schema metadata (:func:`finished_chunks` checks them)."""
    path = chunk_path(out, idx)
    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.table({k: pa.array(v) for k, v in columns.items()})
    table = table.replace_schema_metadata(dict(zip(CHUNK_KEYS, (str(idx).encode(), fingerprint.encode(),
                                                                table_digest(table).encode()))))
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def _chunk_problem(p: Path, idx: int, fingerprint: str) -> str | None:
    """Why the chunk file ``p`` (chunk ``idx``) is not this study's finished chunk ``idx``; None when it is."""
    try:
        table = pq.read_table(p)
    except Exception as e:  # noqa: BLE001 — pyarrow raises several types on a damaged file
        return f"unreadable ({type(e).__name__})"
    md = table.schema.metadata or {}
    got_idx, got_fp, got_sum = (md.get(k, b"").decode(errors="replace") for k in CHUNK_KEYS)
    if not got_sum:
        return "no checksum"
    if got_fp != fingerprint:
        return "of another study"
    if got_idx != str(idx):
        return f"a copy of chunk {got_idx}"
    if table_digest(table) != got_sum:
        return "damaged (checksum mismatch)"
    return None


def finished_chunks(out: Path, fingerprint: str | None = None, n_chunks: int | None = None) -> set[int]:
    """Indices of this study's finished chunks; stray temp files are removed. With a
    ``fingerprint`` every chunk file is checked by content (its index, the study, its table's
    sha256): one that fails (damaged, a copy of another chunk, of another study, beyond
    ``n_chunks``) is removed, to be computed again, and named in one :class:`ChunkWarning`.
    Without one, a readable footer is enough."""
    d = Path(out) / "chunks"
    if not d.is_dir():
        return set()
    for t in d.glob("*.tmp"):
        t.unlink(missing_ok=True)
    done, bad = set(), []
    for p in sorted(d.glob("c*.parquet")):
        try:
            idx = int(p.stem[1:])
        except ValueError:
            bad.append(f"{p.name} (not a chunk name)")
            p.unlink(missing_ok=True)
            continue
        if fingerprint is None:
            try:
                pq.read_metadata(p)
            except Exception:  # unreadable footer: not finished
                p.unlink(missing_ok=True)
                continue
            done.add(idx)
            continue
        why = "beyond the study's chunks" if n_chunks is not None and idx >= n_chunks else \
            _chunk_problem(p, idx, fingerprint)
        if why is None:
            done.add(idx)
        else:
            bad.append(f"{p.name} ({why})")
            p.unlink(missing_ok=True)
    if bad:
        warnings.warn(f"{len(bad)} chunk file{'s' * (len(bad) > 1)} in {d} failed the check and "
                      f"{'are' if len(bad) > 1 else 'is'} computed again: {', '.join(bad)}", ChunkWarning,
                      stacklevel=2)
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


def read_results(out: Path, columns: list[str] | None = None) -> pa.Table:
    """The results table (or some of its ``columns``); read through ``ParquetFile``, which does not
    load ``pyarrow.dataset`` (and pandas with it): a report starts faster."""
    return pq.ParquetFile(Path(out) / "results.parquet").read(columns=columns)


def read_metadata(out: Path) -> dict[str, str]:
    md = pq.read_schema(Path(out) / "results.parquet").metadata or {}
    return {k.decode(): v.decode() for k, v in md.items()}


def write_manifest(out: Path, manifest: dict) -> None:
    p = Path(out) / "study.json"
    tmp = p.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=2))
    os.replace(tmp, p)


def read_manifest(out: Path) -> dict | None:
    """The manifest ``DIR/study.json`` (None when there is none); a corrupt one is a StudyError."""
    p = Path(out) / "study.json"
    if not p.exists():
        return None
    try:
        m = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise StudyError(f"--out {out}: study.json is unreadable or corrupt ({type(e).__name__}); "
                         "remove the folder or choose another one") from None
    if not isinstance(m, dict) or "fingerprint" not in m:
        raise StudyError(f"--out {out}: study.json is not a qadasim study manifest")
    return m


def check_results(out: Path) -> dict[str, np.ndarray]:
    """Check that ``DIR/results.parquet`` is a readable qadasim study table; returns its distinct
    γ values [deg] and algorithms (StudyError naming the problem otherwise)."""
    p = Path(out) / "results.parquet"
    if not p.is_file():
        raise StudyError(f"DIR {out}: no results.parquet (run `qadasim study` first)")
    try:
        schema = pq.read_schema(p)
    except Exception as e:  # noqa: BLE001 — pyarrow raises several types on a corrupt footer
        raise StudyError(f"DIR {out}: results.parquet is not a readable Parquet file ({type(e).__name__})") from None
    missing = [c for c in REQUIRED if c not in schema.names]
    if missing:
        raise StudyError(f"DIR {out}: results.parquet is not a qadasim study table (no column {missing[0]!r})")
    if b"study" not in (schema.metadata or {}):
        raise StudyError(f"DIR {out}: results.parquet has no study metadata (not written by qadasim study)")
    try:
        t = pq.ParquetFile(p).read(columns=["gamma_true_deg", "algorithm"])
    except Exception as e:  # noqa: BLE001
        raise StudyError(f"DIR {out}: results.parquet cannot be read ({type(e).__name__})") from None
    if t.num_rows == 0:
        raise StudyError(f"DIR {out}: results.parquet has no rows")
    g = np.unique(np.round(t.column("gamma_true_deg").to_numpy(), 6))
    return {"gamma_deg": g, "algorithms": np.unique(t.column("algorithm").to_numpy(zero_copy_only=False))}


# --------------------------------------------------------------------------- lock
def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # another user's process: alive
        return True
    return True


def acquire_lock(out: Path) -> Path:
    """Create ``DIR/.lock`` (pid, host, start time), atomically. A lock held by a live process, or
    by one on another host, is a StudyError naming the holder; a lock left by a dead process on
    this host is taken over with a warning on stderr."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    p = out / LOCK
    me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    for _ in range(3):
        try:
            fd = os.open(p, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                held = json.loads(p.read_text(encoding="utf-8"))
                pid, host, started = int(held["pid"]), str(held["host"]), str(held.get("started", "?"))
            except (OSError, ValueError, KeyError, TypeError):
                raise StudyError(f"--out {out}: locked by {p} (unreadable); if no study runs there, "
                                 "remove it") from None
            if host == me["host"] and not _alive(pid):
                print(f"qadasim study: warning: taking over the stale lock of pid {pid} (started {started}, "
                      f"no longer running) in {out}", file=sys.stderr)
                p.unlink(missing_ok=True)
                continue
            raise StudyError(f"--out {out}: in use by pid {pid} on {host} since {started} ({p}); wait for it to "
                             "finish, or remove the lock if that process is gone")
        with os.fdopen(fd, "w") as f:
            json.dump(me, f)
        return p
    raise StudyError(f"--out {out}: could not take the lock {p}")  # pragma: no cover - racing takeovers


def release_lock(out: Path) -> None:
    """Remove ``DIR/.lock`` if this process holds it."""
    p = Path(out) / LOCK
    try:
        if json.loads(p.read_text(encoding="utf-8")).get("pid") == os.getpid():
            p.unlink()
    except (OSError, ValueError, AttributeError):
        pass


#: unit of a results column by its suffix (angles in degrees, as stored)
UNITS = {"_m": "m", "_deg": "deg", "_db": "dB", "_v_per_a": "V/A"}


def _column_unit(name: str) -> str:
    return next((u for suf, u in UNITS.items() if name.endswith(suf)), "1")


def read_dataframe(out: Path):
    """The study's results as a :class:`pandas.DataFrame` (one row per pose × noise level ×
    algorithm × realization, the columns of this module's docstring); ``df.attrs`` holds the
    metadata (``study``, ``scene`` as dicts, ``qadasim_version``, ``seed``, …) and ``units``. A
    folder without a readable study table is a StudyError naming it (:func:`check_results`)."""
    if not isinstance(out, (str, Path)):
        raise StudyError(f"out: a study output folder (a path), got {type(out).__name__}")
    check_results(out)
    t = read_results(out)
    df = t.to_pandas()
    meta = read_metadata(out)
    attrs: dict = {}
    for k, v in meta.items():
        try:
            attrs[k] = json.loads(v) if k in ("study", "scene") else v
        except json.JSONDecodeError:
            attrs[k] = v
    attrs["units"] = {c: _column_unit(c) for c in df.columns}
    df.attrs = attrs
    return df


#: the dims of a study table: every row is one (pose, noise level, algorithm, realization)
DIMS = ("pose_id", "snr_db", "algorithm", "realization")


def to_xarray(df):
    """A results DataFrame as an :class:`xarray.Dataset` over the dims (pose_id, snr_db, algorithm,
    realization) — the named dims ``pose``, ``snr``, ``algorithm``, ``realization`` — with units in
    each variable's attributes; ``ds.to_dataframe()`` gives the table back. A study without SNR
    levels (noise ``physical`` or ``none``: ``snr_db`` NaN) has no ``snr`` dim."""
    missing = [c for c in DIMS if c not in getattr(df, "columns", ())]
    if missing:
        raise StudyError(f"df: a study's results table (read_dataframe), got {type(df).__name__} without "
                         f"the column {missing[0]!r}")
    no_snr = bool(df["snr_db"].isna().all())
    dims = [d for d in DIMS if not (no_snr and d == "snr_db")]
    ds = (df.drop(columns="snr_db") if no_snr else df).set_index(dims).to_xarray()
    for c in ds.data_vars:
        ds[c].attrs["units"] = _column_unit(c)
    ds = ds.rename({"pose_id": "pose"} | ({} if no_snr else {"snr_db": "snr"}))
    if not no_snr:
        ds["snr"].attrs["units"] = "dB"
    ds.attrs = {k: json.dumps(v) if isinstance(v, dict) else v for k, v in df.attrs.items() if k != "units"}
    return ds
