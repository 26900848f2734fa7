"""Render / CIR results to files an engineer opens elsewhere: MATLAB ``.mat`` (scipy.io) and HDF5
(h5py), from :meth:`~qadasim.channel.ChannelResponse.to_xarray` (named dims, units).

Layout (both formats): one array per field (``power_w`` (pose, led, quadrant) [W], ``current_a``,
``status``, ``direct_w``, ``stderr_w``, ``multipath_w`` (…, order), ``cir_w`` (…, delay), …),
the coordinates (``x`` … ``gamma`` per pose [m, rad], ``led`` ids, ``quadrant`` names, ``order``,
``delay`` [s]); per array its ``dims`` ("pose,led,quadrant") and ``units``. In ``.mat`` files the
dims and units are structs ``dims`` and ``units`` keyed by the array's name, the run attributes a
struct ``attrs``; in HDF5 they are attributes of each dataset and of the root. A name with a dot
(``dc_gain.total``) is written with ``__`` (``dc_gain__total``), MATLAB's rules.
When the response knows its LED powers, the DC gains H(0) of
:meth:`~qadasim.channel.ChannelResponse.dc_gain` are added as ``dc_gain.los``, ``dc_gain.orders``, … (``dc_gain__los`` … in the files)
[-]. :func:`read_response` reads either file back into a ChannelResponse (arrays bit for bit; the
DC gains, being derived, are left out).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..channel import STATUS, ChannelResponse
from ..geometry import POSE_COLUMNS
from ..study.store import read_dataframe

__all__ = ["write_response", "read_response", "write_study", "FORMATS", "STUDY_FORMATS"]

FORMATS = {".mat": "mat", ".h5": "hdf5", ".hdf5": "hdf5"}


def _name(n: str) -> str:
    return n.replace(".", "__")


def _unname(n: str) -> str:
    return n.replace("__", ".")


def write_response(resp: ChannelResponse, path) -> Path:
    """Write ``resp`` as ``.mat`` or ``.h5`` (by the suffix of ``path``)."""
    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ValueError(f"{path}: unknown format; use .mat, .h5 or .hdf5")
    ds = resp.to_xarray()
    if resp.led_power_w is not None:
        for k, v in resp.dc_gain().items():
            ds[f"dc_gain.{k}"] = (ds["power_w"].dims + (("order",) if v.ndim == 4 else ()), v, {"units": "1"})
    names = list(ds.data_vars) + [c for c in ds.coords]
    attrs = {k: (v if not isinstance(v, float) or np.isfinite(v) else "nan") for k, v in ds.attrs.items()}
    if fmt == "mat":
        from scipy.io import savemat

        out = {_name(n): np.asarray(ds[n].values) for n in names}
        out["led"] = np.array(list(ds["led"].values), dtype=object)
        out["quadrant"] = np.array(list(ds["quadrant"].values), dtype=object)
        out["dims"] = {_name(n): ",".join(ds[n].dims) for n in names}
        out["units"] = {_name(n): ds[n].attrs.get("units", "1") for n in names}
        out["attrs"] = {k: str(v) for k, v in attrs.items()}
        out["status_names"] = np.array([STATUS[k] for k in sorted(STATUS)], dtype=object)   # status k's name: k + 1
        savemat(path, out, long_field_names=True, do_compression=True)
        return path
    import h5py

    with h5py.File(path, "w") as f:
        for n in names:
            v = np.asarray(ds[n].values)
            if v.dtype.kind in "US":
                v = np.array([str(x) for x in v], dtype=h5py.string_dtype())
            d = f.create_dataset(_name(n), data=v, compression="gzip" if v.size > 1024 and v.dtype.kind == "f" else None)
            d.attrs["dims"] = ",".join(ds[n].dims)
            d.attrs["units"] = ds[n].attrs.get("units", "1")
            for k, a in ds[n].attrs.items():
                if k not in ("units",):
                    d.attrs[k] = a
        for k, v in attrs.items():
            f.attrs[k] = v
    return path


def read_response(path) -> ChannelResponse:
    """A ChannelResponse from a file written by :func:`write_response`."""
    import xarray as xr

    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt == "mat":
        from scipy.io import loadmat

        m = loadmat(path, simplify_cells=True)
        dims, attrs = m["dims"], m["attrs"]
        get = lambda n: m[n]
    elif fmt == "hdf5":
        import h5py

        with h5py.File(path, "r") as f:
            dims = {n: f[n].attrs["dims"] for n in f}
            raw = {n: f[n][()] for n in f}
            attrs = dict(f.attrs)
        get = lambda n: np.array([x.decode() if isinstance(x, bytes) else x for x in raw[n]]) \
            if raw[n].dtype.kind == "O" else raw[n]
    else:
        raise ValueError(f"{path}: unknown format; use .mat, .h5 or .hdf5")
    coords, data = {}, {}
    dims = {n: d for n, d in dims.items() if not _unname(n).startswith("dc_gain.")}   # derived: dc_gain()
    all_dims = {x for d in dims.values() for x in str(d).split(",") if x}
    for n, d in dims.items():
        dd = tuple(str(d).split(",")) if str(d) else ()
        v = np.asarray(get(n))
        if v.ndim < len(dd):            # MATLAB squeezes singleton dims: restore them
            v = v.reshape(_shape(dims, n, m if fmt == "mat" else raw))
        name = _unname(n)
        (coords if name in all_dims or name in POSE_COLUMNS else data)[name] = (dd, v)
    if "status" in data:
        data["status"] = (data["status"][0], np.asarray(data["status"][1]).astype(np.int8))
    ds = xr.Dataset(data, coords=coords, attrs={k: (float("nan") if v == "nan" else v) for k, v in attrs.items()})
    if "cir_bin_s" in ds.attrs:
        ds.attrs["cir_bin_s"] = float(ds.attrs["cir_bin_s"])
    ds.attrs["rays_traced"] = int(float(ds.attrs.get("rays_traced", 0)))
    return ChannelResponse.from_xarray(ds)


def _shape(dims: dict, n: str, store) -> tuple[int, ...]:
    """The full shape of a squeezed .mat array from the sizes of its dims' coordinates."""
    size = {}
    for k, d in dims.items():
        dd = str(d).split(",") if str(d) else []
        if len(dd) == 1:
            size[dd[0]] = np.asarray(store[k]).size
    return tuple(size[d] for d in str(dims[n]).split(","))


#: what :func:`write_study` writes, by suffix
STUDY_FORMATS = {".h5": "hdf5", ".hdf5": "hdf5", ".mat": "mat", ".csv": "csv"}


def write_study(study_dir, path, fmt: str | None = None) -> Path:
    """A finished study's table (``results.parquet``) as HDF5 (one dataset per column, its unit in
    ``units``; the study, the resolved scene and the provenance as root attributes), MATLAB (a
    struct of columns with ``units`` and ``attrs``) or CSV (a unit row under the header).

    ``fmt`` ("h5", "hdf5", "mat" or "csv") overrides the file's suffix."""
    path = Path(path)
    fmt = STUDY_FORMATS.get(f".{fmt.lower()}" if fmt else path.suffix.lower())
    if fmt is None:
        raise ValueError(f"{path}: unknown format; use {', '.join(STUDY_FORMATS)}")
    df = read_dataframe(Path(study_dir))
    units = df.attrs["units"]
    meta = {k: (json.dumps(v) if isinstance(v, (dict, list)) else str(v)) for k, v in df.attrs.items() if k != "units"}
    if fmt == "csv":
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(df.columns)
            w.writerow([units.get(c, "1") for c in df.columns])
            w.writerows(df.itertuples(index=False))
        return path
    cols = {c: (df[c].astype(str).to_numpy(dtype=object) if df[c].dtype == object else df[c].to_numpy())
            for c in df.columns}
    if fmt == "mat":
        from scipy.io import savemat

        savemat(path, {**cols, "units": units, "attrs": meta}, long_field_names=True, do_compression=True)
        return path
    import h5py

    with h5py.File(path, "w") as f:
        for c, v in cols.items():
            data = np.array([str(x) for x in v], dtype=h5py.string_dtype()) if v.dtype == object else v
            d = f.create_dataset(c, data=data, compression="gzip" if v.dtype.kind in "fi" else None)
            d.attrs["units"] = units.get(c, "1")
        for k, v in meta.items():
            f.attrs[k] = v
    return path
