"""Acquisition files: recorded (or simulated) ADC samples of a QADA receiver, in and out.

The format (``qadasim-recording``, version 1; docs/recording.md) is one NPZ (``.npz``) or HDF5
(``.h5``, ``.hdf5``) file of R records of C channels × N samples:

=================  ====================================================================
format             ``"qadasim-recording"``
version            1
sample_rate_hz     f_s [Hz]; must be the scene's ``samples_per_chip · chip_rate_hz``
channels           ``("sum", "lr", "bt")``: V_sum, V_lr, V_bt as acquired; or
                   ``("q1", "q2", "q3", "q4")``: the four TIA outputs, combined here by
                   :func:`~qadasim.signal.frontend.combination_matrix` (signs of
                   docs/conventions.md §2)
units              ``"V"`` (data in volts at the ADC input) or ``"adc_codes"`` (data ×
                   ``volts_per_code`` of its channel is that voltage)
volts_per_code     (C,) [V] (``adc_codes`` only)
difference_gain    G_d of the V_lr, V_bt stages relative to V_sum's: lr and bt are divided by it
                   (1 for quadrant channels, which have no difference stage)
start_time         ISO 8601 time of the first sample (optional)
data               (R, C, N) float (``V``) or integer (``adc_codes``); N a whole number ≥ 1 of
                   code periods N_p = code length × samples_per_chip
poses, pose_ids    (R, 6) true poses [m, rad] and (R,) their ids (optional)
led_ids, led_codes (L,) the scene's LEDs and their code indices, in the scene's order
=================  ====================================================================

In NPZ every key is a member (text as a unicode array); in HDF5 ``data``, ``poses`` and
``pose_ids`` are datasets of the root group and every other key is an attribute of it. Every check
runs at read (:func:`read_recording`): a failure is one :class:`~qadasim.errors.InputError` line
naming the file and the key.

:class:`Recorder` writes the records a signal-chain run acquires
(:func:`~qadasim.signal.chain.measure`'s ``on_record``): one file per pose, ``pose_<id>.npz`` (or
``.h5``), of its R realizations, in volts referred to the nominal stage gains (``difference_gain``
1): exactly what the chain's receiver decoded, so decoding the file gives the same ratios.
"""
from __future__ import annotations

import datetime
import math
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import Scene, SignalSettings
from ..errors import InputError
from .frontend import combination_matrix
from .receiver import receive
from .records import make_plan, resolve_settings

__all__ = ["FORMAT", "VERSION", "SUFFIXES", "CHANNELS_VOLTAGES", "CHANNELS_QUADRANTS", "UNITS", "Recording",
           "read_recording", "write_recording", "receive_recording", "Recorder"]

FORMAT = "qadasim-recording"
VERSION = 1
SUFFIXES = (".npz", ".h5", ".hdf5")
CHANNELS_VOLTAGES = ("sum", "lr", "bt")
CHANNELS_QUADRANTS = ("q1", "q2", "q3", "q4")
UNITS = ("V", "adc_codes")
#: arrays of the HDF5 layout (everything else is an attribute of the root group)
_DATASETS = ("data", "poses", "pose_ids")
_REQUIRED = ("format", "version", "sample_rate_hz", "channels", "units", "data", "led_ids", "led_codes")


@dataclass(frozen=True, eq=False)
class Recording:
    """A checked acquisition file (module docstring; arrays read-only)."""

    path: str
    sample_rate_hz: float
    channels: tuple[str, ...]
    units: str
    difference_gain: float
    data: np.ndarray
    led_ids: tuple[str, ...]
    led_codes: tuple[int, ...]
    volts_per_code: np.ndarray | None = None
    start_time: str | None = None
    poses: np.ndarray | None = None
    pose_ids: np.ndarray | None = None
    version: int = VERSION

    @property
    def n_records(self) -> int:
        return self.data.shape[0]

    @property
    def n_samples(self) -> int:
        return self.data.shape[-1]

    def volts(self) -> np.ndarray:
        """(R, 3, N) V_sum, V_lr, V_bt [V] referred to V_sum's gain: what the receiver takes
        (:func:`~qadasim.signal.receiver.receive`)."""
        v = np.asarray(self.data, float)
        if self.volts_per_code is not None:
            v = v * self.volts_per_code[None, :, None]
        if self.channels == CHANNELS_QUADRANTS:
            return np.einsum("cq,rqn->rcn", combination_matrix(4), v)
        if self.difference_gain != 1.0:
            v = v / np.array([1.0, self.difference_gain, self.difference_gain])[None, :, None]
        return v

    def check_scene(self, scene: Scene) -> None:
        """Whether the recording fits ``scene``: its sample rate, whole code periods, its LEDs and
        codes (one-line :class:`~qadasim.errors.InputError` naming the key otherwise)."""
        s = scene.signal
        fs = s.sample_rate_hz
        if not math.isclose(self.sample_rate_hz, fs, rel_tol=1e-9):
            _fail(self.path, "sample_rate_hz", f"{self.sample_rate_hz:g} Hz, but the scene samples at {fs:g} Hz "
                  f"(signal.samples_per_chip × chip_rate_hz); resample the records or fix the scene")
        n_p = s.code.length * s.samples_per_chip
        if self.n_samples % n_p:
            _fail(self.path, "data", f"{self.n_samples} samples per record is not a whole number of code periods "
                  f"(N_p = {s.code.length} chips × {s.samples_per_chip} samples = {n_p}); keep "
                  f"{max(1, self.n_samples // n_p) * n_p} samples")
        ids, codes = tuple(scene.led_ids), tuple(int(l.code) for l in scene.leds)
        if self.led_ids != ids:
            _fail(self.path, "led_ids", f"{list(self.led_ids)}, but the scene's LEDs are {list(ids)}")
        if self.led_codes != codes:
            _fail(self.path, "led_codes", f"{list(self.led_codes)}, but the scene's LEDs {list(ids)} have codes "
                  f"{list(codes)}")


def _fail(path, key: str, why: str):
    raise InputError(f"recording {path}: {key}: {why}")


def _text(v) -> str:
    a = np.asarray(v)
    if a.ndim != 0:
        raise TypeError("not one text")
    v = a.item()
    if isinstance(v, bytes):
        v = v.decode("utf-8")
    if not isinstance(v, str):
        raise TypeError("not a text")
    return v


def _texts(v) -> tuple[str, ...]:
    a = np.asarray(v)
    if a.ndim != 1 or a.dtype.kind not in "USO":
        raise TypeError("not a list of texts")
    out = tuple(x.decode("utf-8") if isinstance(x, bytes) else x for x in a.tolist())
    if not all(isinstance(x, str) for x in out):
        raise TypeError("not a list of texts")
    return out


def _number(v) -> float:
    a = np.asarray(v)
    if a.ndim != 0 or a.dtype.kind not in "iuf":
        raise TypeError("not one number")
    return float(a)


def _load(path: Path) -> dict:
    """The file's keys as arrays (everything read here, so that a truncated member fails here)."""
    suffix = path.suffix.lower()
    if suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        for k, v in f.attrs.items():
            out[k] = v
        for k in f.keys():
            if not isinstance(f[k], h5py.Dataset):
                raise ValueError(f"{k} is a group, not a dataset")
            out[k] = f[k][()]
    return out


def read_recording(path, scene: Scene | None = None) -> Recording:
    """Read and check an acquisition file (module docstring); with ``scene`` also
    :meth:`Recording.check_scene`."""
    p = Path(path)
    if p.suffix.lower() not in SUFFIXES:
        raise InputError(f"recording {path}: not an acquisition file: the suffix must be one of "
                         f"{', '.join(SUFFIXES)} (docs/recording.md)")
    if not p.is_file():
        raise InputError(f"recording {path}: no such file")
    try:
        raw = _load(p)
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as e:
        why = str(e).splitlines()[0] if str(e).strip() else type(e).__name__
        raise InputError(f"recording {path}: cannot read it (truncated or not a {p.suffix} file: {why})") from None
    rec = _check(raw, str(path))
    if scene is not None:
        rec.check_scene(scene)
    return rec


def _check(raw: dict, path: str) -> Recording:
    for k in _REQUIRED:
        if k not in raw:
            _fail(path, k, "missing (docs/recording.md lists the keys)")

    def get(key, conv, what):
        try:
            return conv(raw[key])
        except (TypeError, ValueError, UnicodeDecodeError):
            _fail(path, key, f"must be {what}")

    fmt = get("format", _text, "a text")
    if fmt != FORMAT:
        _fail(path, "format", f"{fmt!r}, not {FORMAT!r}")
    version = get("version", _number, "an integer")
    if version != int(version) or not 1 <= version <= VERSION:
        _fail(path, "version", f"{version:g}; this qadasim reads version {VERSION}")
    fs = get("sample_rate_hz", _number, "a number [Hz]")
    if not (math.isfinite(fs) and fs > 0):
        _fail(path, "sample_rate_hz", f"{fs:g} Hz; must be finite and > 0")
    channels = get("channels", _texts, "a list of channel names")
    if channels not in (CHANNELS_VOLTAGES, CHANNELS_QUADRANTS):
        _fail(path, "channels", f"{list(channels)}; must be {list(CHANNELS_VOLTAGES)} or {list(CHANNELS_QUADRANTS)}")
    C = len(channels)
    units = get("units", _text, "a text")
    if units not in UNITS:
        _fail(path, "units", f"{units!r}; must be one of {', '.join(UNITS)}")
    if "difference_gain" in raw:
        gd = get("difference_gain", _number, "a number")
        if not (math.isfinite(gd) and gd > 0):
            _fail(path, "difference_gain", f"{gd:g}; must be finite and > 0")
        if channels == CHANNELS_QUADRANTS and gd != 1.0:
            _fail(path, "difference_gain", f"{gd:g}, but quadrant channels pass no difference stage (give 1 or leave "
                  "it out)")
    elif channels == CHANNELS_VOLTAGES:
        _fail(path, "difference_gain", "missing (the gain of the lr, bt stages relative to sum's; 1 if none)")
    else:
        gd = 1.0
    data = np.asarray(raw["data"])
    if data.ndim == 2:
        data = data[None]
    if data.ndim != 3:
        _fail(path, "data", f"shape {data.shape}; must be (records, channels, samples)")
    R, C_d, N = data.shape
    if C_d != C:
        _fail(path, "data", f"{C_d} channels, but channels lists {C} ({', '.join(channels)})")
    if R < 1 or N < 1:
        _fail(path, "data", f"shape {data.shape} holds no samples")
    vpc = None
    if units == "V":
        if data.dtype.kind != "f":
            _fail(path, "data", f"dtype {data.dtype}; volts must be floating point (integers: units adc_codes)")
        if "volts_per_code" in raw:
            _fail(path, "volts_per_code", "given with units 'V'; use units 'adc_codes' for ADC codes")
    else:
        if data.dtype.kind not in "iu":
            _fail(path, "data", f"dtype {data.dtype}; ADC codes must be integers")
        if "volts_per_code" not in raw:
            _fail(path, "volts_per_code", "missing (needed with units 'adc_codes': the volts of one code per channel)")
        vpc = np.asarray(raw["volts_per_code"])
        if vpc.shape != (C,) or vpc.dtype.kind not in "iuf":
            _fail(path, "volts_per_code", f"must be {C} numbers (one per channel), got shape {vpc.shape}")
        vpc = vpc.astype(float)
        if not (np.isfinite(vpc).all() and (vpc > 0).all()):
            _fail(path, "volts_per_code", f"{vpc.tolist()}; every step must be finite and > 0 [V]")
    if data.dtype.kind == "f":
        bad = ~np.isfinite(data)
        if bad.any():
            r, c, n = np.argwhere(bad)[0]
            _fail(path, "data", f"{int(bad.sum())} samples are NaN or infinite (first: record {r}, channel "
                  f"{channels[c]}, sample {n})")
    start = None
    if "start_time" in raw:
        start = get("start_time", _text, "an ISO 8601 time text")
        try:
            datetime.datetime.fromisoformat(start.replace("Z", "+00:00"))
        except ValueError:
            _fail(path, "start_time", f"{start!r} is not an ISO 8601 time (e.g. 2024-05-01T12:00:00Z)")
    ids = get("led_ids", _texts, "a list of LED ids")
    codes = np.asarray(raw["led_codes"])
    if codes.shape != (len(ids),) or codes.dtype.kind not in "iu" or (codes < 0).any():
        _fail(path, "led_codes", f"must be {len(ids)} non-negative integers (one per LED of led_ids)")
    if len(set(ids)) != len(ids) or not ids:
        _fail(path, "led_ids", f"{list(ids)}; need one or more distinct ids")
    poses = pids = None
    if "poses" in raw:
        poses = np.asarray(raw["poses"])
        if poses.shape != (R, 6) or poses.dtype.kind not in "iuf" or not np.isfinite(poses).all():
            _fail(path, "poses", f"must be ({R}, 6) finite numbers (x, y, z [m], alpha, beta, gamma [rad] per "
                  f"record), got shape {poses.shape}")
        poses = poses.astype(float)
    if "pose_ids" in raw:
        pids = np.asarray(raw["pose_ids"])
        if pids.shape != (R,) or pids.dtype.kind not in "iu" or (pids < 0).any():
            _fail(path, "pose_ids", f"must be {R} non-negative integers (one per record)")
        pids = pids.astype(np.int64)
    known = set(_REQUIRED) | {"difference_gain", "volts_per_code", "start_time", "poses", "pose_ids"}
    extra = sorted(set(raw) - known)
    if extra:
        _fail(path, extra[0], f"unknown key (the format's keys: {', '.join(sorted(known))})")
    for a in (data, vpc, poses, pids):
        if a is not None:
            a.setflags(write=False)
    return Recording(path=path, sample_rate_hz=fs, channels=channels, units=units, difference_gain=gd, data=data,
                     led_ids=ids, led_codes=tuple(int(c) for c in codes), volts_per_code=vpc, start_time=start,
                     poses=poses, pose_ids=pids, version=int(version))


def write_recording(path, data, *, sample_rate_hz: float, led_ids, led_codes, channels=CHANNELS_VOLTAGES,
                    units: str = "V", volts_per_code=None, difference_gain: float | None = 1.0,
                    start_time: str | None = None, poses=None, pose_ids=None) -> Recording:
    """Write an acquisition file (NPZ or HDF5 by the suffix of ``path``; keys: module docstring).
    The content is checked as :func:`read_recording` checks it before anything is written."""
    p = Path(path)
    if p.suffix.lower() not in SUFFIXES:
        raise InputError(f"recording {path}: the suffix must be one of {', '.join(SUFFIXES)}")
    raw = {"format": np.array(FORMAT), "version": np.array(VERSION), "sample_rate_hz": np.array(float(sample_rate_hz)),
           "channels": np.array(list(channels)), "units": np.array(units), "data": np.asarray(data),
           "led_ids": np.array([str(i) for i in led_ids]), "led_codes": np.asarray(led_codes, np.int64)}
    for k, v in (("volts_per_code", volts_per_code), ("difference_gain", difference_gain),
                 ("start_time", start_time), ("poses", poses), ("pose_ids", pose_ids)):
        if v is not None:
            raw[k] = np.asarray(v) if k != "start_time" else np.array(str(v))
    rec = _check(raw, str(path))
    if p.suffix.lower() == ".npz":
        with open(p, "wb") as fh:                  # np.savez would append .npz to another name
            np.savez_compressed(fh, **raw)
        return rec
    import h5py

    with h5py.File(p, "w") as f:
        for k, v in raw.items():
            if k in _DATASETS:
                f.create_dataset(k, data=v, compression="gzip" if k == "data" else None)
            elif v.dtype.kind == "U":
                f.attrs[k] = v.tolist() if v.ndim else str(v)
            else:
                f.attrs[k] = v
    return rec


def receive_recording(rec: Recording, scene: Scene, acquisition: str | None = None,
                      ratio_rule: str | None = None) -> dict[str, np.ndarray]:
    """The scene's receiver (:func:`~qadasim.signal.receiver.receive`) on the recording's records:
    (R, L) ``px``, ``py``, ``detect``, ``psr``, ``lag``, ``amplitude`` and, fractional, ``tau``
    [samples] and ``eps``. ``acquisition`` overrides ``signal.hardware.receiver.acquisition``
    (``"fractional"`` for unknown code phases and clock offsets), ``ratio_rule`` the scene's."""
    rec.check_scene(scene)
    s = resolve_settings(scene, ratio_rule=ratio_rule)
    if acquisition is not None:
        d = s.model_dump()
        d["hardware"]["receiver"]["acquisition"] = acquisition
        s = SignalSettings.model_validate(d)
    plan = make_plan(s, rec.led_codes)
    return receive(s, rec.volts(), plan.wave_spec, plan.band, plan.n_period)


class Recorder:
    """``on_record`` of :func:`~qadasim.signal.chain.measure` that writes each pose's records as one
    file ``<folder>/pose_<id>.<fmt>`` (module docstring) once its R realizations are in.

    ============  ==============================================================
    folder        existing folder to write in
    scene         the scene the chain runs (LED ids, codes, sample rate)
    poses         (P, 6) true poses [m, rad]
    realizations  R realizations per pose
    pose_ids      (P,) ids for the file names and the ``pose_ids`` key (default 0 … P−1)
    fmt           ``"npz"`` or ``"h5"``
    ============  ==============================================================
    ``files`` lists what was written."""

    def __init__(self, folder, scene: Scene, poses: np.ndarray, realizations: int, pose_ids=None, fmt: str = "npz"):
        if fmt not in ("npz", "h5"):
            raise InputError(f"record format: {fmt!r}; must be npz or h5")
        self.folder, self.scene, self.fmt = Path(folder), scene, fmt
        self.poses = np.asarray(poses, float).reshape(-1, 6)
        self.R = int(realizations)
        self.pose_ids = np.arange(len(self.poses)) if pose_ids is None else np.asarray(pose_ids, np.int64)
        self.files: list[Path] = []
        self._parts: dict[int, list[tuple[int, np.ndarray]]] = {}

    def __call__(self, p: int, r0: int, records: np.ndarray) -> None:
        parts = self._parts.setdefault(p, [])
        parts.append((r0, np.array(records, float)))
        if sum(len(v) for _, v in parts) < self.R:
            return
        data = np.concatenate([v for _, v in sorted(parts, key=lambda t: t[0])])
        del self._parts[p]
        pid = int(self.pose_ids[p])
        path = self.folder / f"pose_{pid:06d}.{self.fmt}"
        try:
            write_recording(path, data, sample_rate_hz=self.scene.signal.sample_rate_hz, led_ids=self.scene.led_ids,
                            led_codes=[int(l.code) for l in self.scene.leds], difference_gain=1.0,
                            poses=np.repeat(self.poses[p:p + 1], len(data), 0), pose_ids=np.full(len(data), pid))
        except OSError as e:                       # a full disk, a folder that refuses
            raise InputError(f"recording {path}: cannot write ({e.strerror or e})") from None
        self.files.append(path)
