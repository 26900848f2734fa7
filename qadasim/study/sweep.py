"""Run a study: fixed chunks of poses, each rendered once, realizations vectorised, on Dask.

===============  ==========================================================================
study            validated :class:`~qadasim.study.spec.Study` (or a path / bundled name)
out              output directory (see :mod:`qadasim.study.store`)
workers          1: run in this process; N > 1: a Dask LocalCluster of N single-threaded
                 process workers (spawned; each builds its own scenes, nothing from Mitsuba
                 is pickled)
scheduler        address of an existing Dask scheduler (overrides ``workers``)
resume           continue an interrupted run: finished chunks are kept, the rest redone
progress         a tqdm bar on a terminal
===============  ==========================================================================

Reproducibility: a chunk's numbers depend only on the study and the chunk's pose ids — the render
seed comes from the study seed as the engine's ``chunk_options`` says (the ray tracer: study seed
and chunk index), the noise from (study seed, noise level, pose id) and the perturbations from
(study seed, pose id) — so any worker count or completion order gives a bitwise-identical table.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..config import Scene, load_scene, parse_scene, scene_to_si
from ..config.args import count
from ..config.resources import check_memory, check_workers
from ..engines import get_engine, prepare, render
from ..errors import OptionsError, StudyError
from ..geometry import POSE_COLUMNS
from ..estimate.roomaware import room_model
from ..pipeline import check_signal_work, estimate
from ..seeds import derive_seed
from ..signal.chain import REASON_CODE
from ..signal.gain import beyond_grid
from ..version import __version__
from . import store
from .spec import Study, identity, load_study, what_changed

__all__ = ["run_study", "run_chunk", "chunk_rows"]


def _believed_leds(study: Study, scene: Scene, pose_ids: np.ndarray, R: int) -> np.ndarray | None:
    if not study.perturbations:
        return None
    base = np.broadcast_to(scene.led_positions, (len(pose_ids), R) + scene.led_positions.shape).copy()
    for j, pert in enumerate(study.perturbations):
        k = scene.led_ids.index(pert.led)
        sig = np.broadcast_to(np.asarray(pert.sigma_m, float), (3,))
        for i, pid in enumerate(pose_ids):
            rng = np.random.default_rng(np.random.SeedSequence([study.seed, 0x9E37, j, int(pid)]))
            base[i, :, k] += rng.normal(0.0, 1.0, (R, 3)) * sig
    return base


#: the room models of this process, by (assumed room, scene, poses): a worker builds each once
_ROOM_MODELS: dict[tuple[str, ...], object] = {}


def _room_model(study: Study, scene: Scene, allp: np.ndarray):
    """The study's room model, built once per process (its start table is cached on the model)."""
    assumed = load_scene(study.room_model)             # cheap; keys on its content, not its path
    key = tuple(json.dumps(x, sort_keys=True) for x in (assumed.model_dump(mode="json"),
                                                        scene.model_dump(mode="json"),
                                                        study.poses.model_dump(mode="json")))
    if key not in _ROOM_MODELS:
        if len(_ROOM_MODELS) >= 4:
            _ROOM_MODELS.clear()
        _ROOM_MODELS[key] = room_model(scene, assumed, poses=allp)
    return _ROOM_MODELS[key]


def chunk_rows(study: Study, scene: Scene, idx: int) -> dict[str, np.ndarray]:
    """Compute one chunk: its table columns (see :mod:`qadasim.study.store`)."""
    allp = study.all_poses()
    i0, i1 = idx * study.chunk_poses, min((idx + 1) * study.chunk_poses, len(allp))
    truth = allp[i0:i1]
    pose_ids = np.arange(i0, i1)
    opts = get_engine(study.engine.name).chunk_options(study.engine.options(), study.seed, idx)
    resp = render(scene, truth, engine=study.engine.name, options=opts)
    R = study.realizations
    believed = _believed_leds(study, scene, pose_ids, R)
    rm = None if study.room_model is None else _room_model(study, scene, allp)
    cols: dict[str, list] = {}
    for lvl_i, snr in enumerate(study.noise.levels()):
        res = estimate(scene, truth, algorithm=study.algorithms, inverse=study.inverse, realizations=R, room_model=rm,
                       seed=derive_seed(study.seed, 2, lvl_i), snr_db=snr, noise=study.noise.mode,
                       ratio_rule=study.noise.ratio_rule, pose_ids=pose_ids, response=resp,
                       led_positions=believed, snr_reference=study.noise.snr_reference,
                       gain_over=allp)     # gain_poses = "call": the whole study's poses, one gain for every chunk
        for alg in study.algorithms:
            e = res[alg]
            m = res.measurement
            n = len(truth) * R
            rep = lambda a: np.repeat(a, R)
            block = {
                "pose_id": rep(pose_ids).astype(np.int64),
                **{f"{c}_true_m": rep(truth[:, i]) for i, c in enumerate(POSE_COLUMNS[:3])},
                **{f"{c}_true_deg": rep(np.degrees(truth[:, i])) for i, c in enumerate(POSE_COLUMNS[3:], 3)},
                "snr_db": np.full(n, np.nan if snr is None else snr),
                "algorithm": np.array([alg] * n, dtype=object),
                "realization": np.tile(np.arange(R, dtype=np.int32), len(truth)),
                **{f"{c}_m": e.poses[..., i].ravel() for i, c in enumerate(POSE_COLUMNS[:3])},
                **{f"{c}_deg": np.degrees(e.poses[..., i]).ravel() for i, c in enumerate(POSE_COLUMNS[3:], 3)},
                **{f"err_{c}_m": e.errors[c].ravel() for c in (*POSE_COLUMNS[:3], "position")},
                **{f"err_{c}_deg": np.degrees(e.errors[c]).ravel() for c in (*POSE_COLUMNS[3:], "rotation")},
                "ok": e.ok.ravel(),
                "reason": e.reason.ravel().astype(str).astype(object),
                "n_detected": e.detected.sum(-1).ravel().astype(np.int8),
                "n_nonlinear": (np.full(n, -1) if e.nonlinear is None else rep(e.nonlinear.sum(-1))).astype(np.int8),
                "n_missed": (m.reason_code == REASON_CODE["undetected"]).sum(-1).ravel().astype(np.int8),
                "n_clipped": (m.reason_code == REASON_CODE["clipped"]).sum(-1).ravel().astype(np.int8),
                "n_saturated": (m.reason_code == REASON_CODE["saturated"]).sum(-1).ravel().astype(np.int8),
                "clipped": np.asarray(m.clipped, bool).reshape(len(truth), R).ravel(),
                "gain_v_per_a": np.full(n, m.gain_v_per_a),
                "difference_gain": np.full(n, m.settings.difference_gain),
                "adc_utilisation": rep(m.adc_utilisation),
                "reflected_over_direct": rep(_reflected_over_direct(resp)),
            }
            for k, v in block.items():
                cols.setdefault(k, []).append(v)
    return {k: np.concatenate(v) for k, v in cols.items()}


def _reflected_over_direct(resp) -> np.ndarray:
    """(P,) the reflected light on the receiver over its direct light, all LEDs seen (NaN: none seen)."""
    ok = resp.ok[..., None]
    direct = np.where(ok, resp.direct_w, 0.0).sum((1, 2))
    refl = np.where(ok, resp.power_w - resp.direct_w, 0.0).sum((1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(direct > 0, refl / direct, np.nan)


def run_chunk(study_data: dict, scene_data: dict, base_dir: str, idx: int, out: str,
              threads: int | None = None, fingerprint: str = "") -> tuple[int, int]:
    """Worker entry point: plain data in (picklable), one finished Parquet file out.

    ``threads`` caps the signal chain's threads (Dask workers: 1 each, the cluster parallelises);
    ``fingerprint`` (the study's) goes into the chunk file, which a resume checks.
    """
    if threads is not None:
        import os

        os.environ["QADASIM_THREADS"] = str(threads)
    study = Study.model_validate(study_data)
    scene = parse_scene(scene_data, base_dir=Path(base_dir))
    cols = chunk_rows(study, scene, idx)
    store.write_chunk(Path(out), idx, cols, fingerprint)
    return idx, len(cols["pose_id"])


def _furniture(scene: Scene) -> list[dict]:
    """The room's furniture as boxes in the world frame [m] (what the report draws on its maps)."""
    if scene.room is None:
        return []
    return [{"file": Path(m.file).name, "lo": m.bounds()[0].tolist(), "hi": m.bounds()[1].tolist()}
            for m in scene.room.meshes] + \
        [{"file": m.name or f"box {k}", "lo": m.bounds()[0].tolist(), "hi": m.bounds()[1].tolist()}
         for k, m in enumerate(scene.room.boxes)]


def _manifest(study: Study, scene: Scene, n_chunks: int) -> dict:
    return {"study": study.name, **identity(study, scene), "n_chunks": n_chunks,
            "n_poses": int(len(study.all_poses())), "qadasim": __version__}


#: bytes per row of the results table in memory while the chunks are merged (28 columns) [bytes]
ROW_BYTES = 400


def _check_dir(out: Path, man: dict, resume: bool) -> None:
    """Refuse to reuse anything in ``out`` that is not provably this study's (module docstring)."""
    old = store.read_manifest(out)
    if old is None:
        left = [n for n in ("chunks", "results.parquet") if (out / n).exists()]
        if left and (left != ["chunks"] or any((out / "chunks").glob("c*.parquet"))):
            raise StudyError(f"--out {out}: holds {' and '.join(left)} but no study.json, so they cannot be "
                             "checked against this study; remove them or choose another directory")
        return
    if not resume:
        raise StudyError(f"--out {out}: holds a study already; pass --resume to continue it, "
                         "or choose another directory")
    if old.get("fingerprint") != man["fingerprint"]:
        raise StudyError(f"--resume: {out} holds study {old.get('study')!r} with different settings: "
                         f"{what_changed(old, man)}; run it in another directory")


def _check_scheduler(scheduler) -> str:
    """The ``--scheduler`` address, checked before any work: a string whose protocol Dask knows,
    and for ``tls://`` / ``wss://`` a TLS configuration (Dask's ``distributed.comm.tls`` settings:
    without them the connection cannot even be tried)."""
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise StudyError(f"--scheduler: an address such as tcp://host:8786, got {scheduler!r}")
    from distributed.comm.registry import backends
    from distributed.security import Security

    proto = scheduler.split("://", 1)[0].lower() if "://" in scheduler else "tcp"
    if proto not in backends:
        raise StudyError(f"--scheduler {scheduler}: unknown protocol {proto!r} (known: {', '.join(sorted(backends))})")
    if proto in ("tls", "wss") and Security().get_connection_args("client").get("ssl_context") is None:
        raise StudyError(f"--scheduler {scheduler}: a {proto}:// address needs a TLS client configuration "
                         "(Dask's distributed.comm.tls.ca-file and client cert/key), and none is set; "
                         "configure it or use tcp://")
    return scheduler


def _connect(scheduler: str):
    from dask.distributed import Client

    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError, TypeError) as e:
        raise StudyError(f"--scheduler {scheduler}: cannot connect ({type(e).__name__}: {str(e)[:120]})") from None


#: how long to wait for a Dask scheduler given by address [s]
CONNECT_TIMEOUT_S = 10


def run_study(study, out, workers: int = 1, scheduler: str | None = None, resume: bool = False,
              progress: bool | None = None, study_text: str | None = None, base_dir: Path | None = None) -> Path:
    """Run (or resume) a study; returns the path of ``results.parquet``.

    Everything is checked before the output folder is touched: the study and its scene, the
    arguments, the memory the table needs, and the folder itself. The folder's ``study.json``
    records the study's identity (:func:`~qadasim.study.spec.identity`): a resumed run must match
    it (the study, the resolved scene, every file the scene names, the qadasim version) or it is
    refused with what changed, and chunks without a ``study.json`` are never reused. A lock file
    (``DIR/.lock``) keeps a second process off the same folder."""
    if isinstance(study, (str, Path)):
        study, scene, study_text, path = load_study(study)
        base_dir = path.resolve().parent if base_dir is None else base_dir
    elif isinstance(study, Study):
        scene = study.resolve_scene(base_dir)
        study = study.model_copy(update={"engine": study.engine.resolved(scene)}).resolve_probes(base_dir)
    else:
        raise OptionsError(f"study: a Study, a path or a bundled name, got {type(study).__name__}")
    workers = count("workers", workers, 1, 1024)
    if scheduler is not None:
        scheduler = _check_scheduler(scheduler)
    elif workers > 1:
        check_workers(workers)             # local processes only: a scheduler brings its own
    if not isinstance(resume, bool):
        raise OptionsError(f"resume: must be True or False, got {resume!r}")
    if not isinstance(out, (str, Path)):
        raise OptionsError(f"out: the study's output folder (a path), got {type(out).__name__}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out}: exists and is not a directory")
    # each chunk is one estimate call: its signal-chain bound is checked here, before any chunk runs
    check_signal_work(scene, min(study.chunk_poses, len(study.all_poses())), study.realizations)
    if scene.signal.gain == "auto" and scene.signal.gain_poses == "call":
        beyond_grid(scene, study.all_poses())          # the one gain of every chunk stays within its bound
    n_rows = study.n_rows()
    check_memory(ROW_BYTES * n_rows, f"the results table of study {study.name!r} ({n_rows:,} rows)",
                 "lower the realizations, the noise levels, the algorithms or the number of poses")
    n_chunks = study.n_chunks()
    man = _manifest(study, scene, n_chunks)
    _check_dir(out, man, resume)
    client = _connect(scheduler) if scheduler is not None else None
    try:
        store.acquire_lock(out)
    except BaseException:
        if client is not None:
            client.close()
        raise
    try:
        _check_dir(out, man, resume)      # again under the lock: another process may have started
        return _run(study, scene, out, man, workers, client, progress, study_text, base_dir)
    finally:
        store.release_lock(out)


def _run(study: Study, scene: Scene, out: Path, man: dict, workers: int, client, progress, study_text, base_dir):
    n_chunks = man["n_chunks"]
    store.write_manifest(out, man)
    done = store.finished_chunks(out, man["fingerprint"], n_chunks)
    todo = [i for i in range(n_chunks) if i not in done]
    if progress is None:
        progress = sys.stderr.isatty()
    bar = tqdm(total=n_chunks, initial=len(done), unit="chunk", desc=study.name, disable=not progress)
    sd, cd = study.model_dump(mode="json"), scene.model_dump(mode="json")
    bdir = str(Path(base_dir).resolve()) if base_dir else str(Path.cwd())
    t0 = time.perf_counter()
    if todo:          # what every chunk shares (the hybrid engine's probes), before the workers need it
        eng = get_engine(study.engine.name)
        opts = eng.chunk_options(study.engine.options(), study.seed, 0)
        prepare(scene, eng.name, eng.with_options(opts, progress=progress), study.all_poses())
    if study.room_model is not None and todo:
        _room_model(study, scene, study.all_poses())                    # its probes, once
    try:
        if client is None and workers == 1:
            for i in todo:
                run_chunk(sd, cd, bdir, i, str(out), fingerprint=man["fingerprint"])
                bar.update()
        else:
            from dask.distributed import Client, LocalCluster, as_completed

            cluster = None
            if client is None:
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)
                client = Client(cluster)
            try:
                futs = [client.submit(run_chunk, sd, cd, bdir, i, str(out), 1, man["fingerprint"], pure=False,
                                      key=f"chunk-{i}-{man['fingerprint']}") for i in todo]
                for f in as_completed(futs):
                    f.result()  # re-raises a worker's exception here
                    bar.update()
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    finally:
        bar.close()
    meta = {"study_toml": study_text or "", "study": json.dumps(sd), "scene": json.dumps(scene_to_si(scene)),
            "qadasim_version": __version__, "seed": str(study.seed), "fingerprint": man["fingerprint"],
            "elapsed_s_last_run": f"{time.perf_counter() - t0:.3f}", "furniture": json.dumps(_furniture(scene))}
    return store.merge(out, n_chunks, meta)
