"""Compile the tracker's numba kernels before their first call, side by side in worker processes.

numba compiles a kernel on its first call and keeps the machine code on disk
(``NUMBA_CACHE_DIR``, one folder per version of the kernels' source: :mod:`vimocap._runtime`). On a
fresh install the first calibration and tracking therefore stop for minutes, compiling one kernel
after another on one core while the others wait. :func:`precompile_kernels` calls each group of
kernels (:data:`GROUPS`) on tiny inputs of the types the pipeline passes them, the groups spread
over worker processes (one per core), so that the kernels compile at the same time; the pipeline
then loads them from the cache. A marker in the cache folder records that it is done, so later
runs skip it at the cost of one file check.

Why tiny inputs of the pipeline's own types: numba compiles once per signature (dtypes, number of
dimensions, layout, read-only or not), so a group must reach each kernel through the same public
function, with arrays made the same way, as the calibration and tracking do
(``tests/test_precompile.py`` runs a session's stages after the groups and checks that nothing new
compiles).

``start_precompile`` runs it in the background (the demo starts it before synthesis; the stages
wait for it before their first kernel call: :func:`wait_precompiled`); ``vimocap precompile`` runs
it from the command line, e.g. once after installing.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from vimocap._validate import check_choice

log = logging.getLogger(__name__)

__all__ = ["CALIBRATION_GROUPS", "GROUPS", "SHAPES", "PrecompileReport", "cache_folder", "groups_for", "is_precompiled",
           "precompile_kernels", "start_precompile", "wait_precompiled"]

#: The folder in the cache folder that holds one marker per group compiled.
MARKER = "vimocap-precompiled"


def _scene():
    """A tiny scene of the pipeline's types: the bundled body surface fitted to a height, 3
    cameras of 48 x 32 pixels, two poses, a frame's masks (a box: what they show does not matter
    to the compiler), edge distances and keypoints, and five tracking sensors placed as in the
    paper. Nothing here calls a kernel, so that each group compiles only its own."""
    import numpy as np

    from vimocap.body.surface import load_shape_space, surface_model
    from vimocap.geometry import exp_so3
    from vimocap.vision.camera import Camera, intrinsic_matrix
    from vimocap.vision.energy import FrameObservation
    from vimocap.vision.keypoints import keypoint_mapping

    model = surface_model(load_shape_space(), None, 1.7)
    K = intrinsic_matrix(40.0, 40.0, 23.5, 15.5)
    cams = [Camera.look_at(f"c{k}", 48, 32, K, [4.0 * np.cos(a), 4.0 * np.sin(a), 1.2], [0.0, 0.0, 0.9])
            for k, a in enumerate(2 * np.pi * np.arange(3) / 3)]
    x0 = model.zero_pose()
    x0[2] = 0.95
    X = np.tile(x0, (2, 1))
    X[1, 6:] += 0.1
    masks = np.zeros((len(cams), 32, 48), dtype=np.uint8)
    masks[:, 4:30, 18:30] = 1
    mapping = keypoint_mapping("mediapipe_pose_33", model, feet=False)
    kp = np.zeros((len(cams), 33, 3))
    kp[:, :, :2] = 20.0
    kp[:, :, 2] = 0.9
    obs = FrameObservation(masks, edge_dt=np.full(masks.shape, 2.0, np.float32), keypoints=kp)
    rng = np.random.default_rng(0)
    sensors = [(f"imu_{s}", s, exp_so3(rng.normal(size=3) * 0.2))
               for s in ("pelvis", "r_shank", "l_shank", "r_forearm", "l_forearm")]
    return model, cams, x0, X, obs, mapping, sensors


def _tracker(scene, mode: str, shape: str):
    import dataclasses

    from vimocap.manifold.split import split_for_sensors
    from vimocap.stages.track import TrackConfig
    from vimocap.tracking.annealing import AnnealingConfig
    from vimocap.tracking.tracker import Tracker

    model, cams, _x0, _X, _obs, mapping, sensors = scene
    tc = TrackConfig().tracker
    cfg = dataclasses.replace(tc, mode=mode, shape=shape, annealing=AnnealingConfig(particles=8, layers=1),
                              refine=dataclasses.replace(tc.refine, particles=4, layers=1))
    split = split_for_sensors(model, sensors) if mode != "video" else None
    return Tracker(model, cams, cfg, split=split, keypoint_mapping=mapping)


def _limb(model):
    import numpy as np

    moving = np.zeros(model.n_segments, dtype=bool)
    moving[model.segment_index("l_forearm")] = True
    return moving


def _group_mesh_full() -> None:
    """The skinned mesh energy of every particle (the annealing on the mesh)."""
    scene = _scene()
    _tracker(scene, "video", "mesh").energy(scene[4], scene[3])


def _limb_refinement(shape: str) -> None:
    """A limb's refinement drawn as ``shape``: the held body drawn once, the moving part per
    particle."""
    scene = _scene()
    model, _cams, x0, X, obs = scene[:5]
    trk = _tracker(scene, "video", shape)
    moving = _limb(model)
    trk.energy(obs, X, moving, trk.moving_base(obs, x0, moving))


def _group_mesh_moving() -> None:
    """A limb's refinement on the mesh: the held triangles drawn once, the moving ones per
    particle."""
    _limb_refinement("mesh")


def _group_mesh_render() -> None:
    """The mesh's silhouettes drawn whole (the evaluation's IoU, the subject fit) and the
    surface's normals (a fitted subject's skin offset)."""
    from vimocap.body.fk import forward_kinematics
    from vimocap.body.mesh import vertex_normals
    from vimocap.body.surface import body_surface, pose_surface
    from vimocap.vision.mesh_render import project_mesh, render_mesh_silhouettes

    model, cams, _x0, X = _scene()[:4]
    surface = body_surface(model)
    verts = pose_surface(surface, forward_kinematics(model, X))
    render_mesh_silhouettes(project_mesh(verts, surface.triangles, cams))
    vertex_normals(verts[0], surface.triangles)


def _group_capsules() -> None:
    """The capsule energy of every particle (the capsule tracker; the calibration's heading search,
    whatever the tracker's shape) and the capsules' silhouettes drawn whole (a capsule RESULT's
    IoU and report overlays)."""
    from vimocap.vision.energy import EnergyWeights, image_energy
    from vimocap.vision.render import project_capsules, render_silhouettes

    scene = _scene()
    model, cams, _x0, X, obs = scene[:5]
    _tracker(scene, "video", "capsules").energy(obs, X)
    image_energy(project_capsules(model, cams, X), obs, EnergyWeights(silhouette=1.0, chamfer=0.0))
    render_silhouettes(project_capsules(model, cams, X))


def _group_capsules_moving() -> None:
    """A limb's refinement on capsules: the held capsules drawn once, the moving ones per
    particle."""
    _limb_refinement("capsules")


def _group_inertial() -> None:
    """What the IMUs add: the manifold's inverse kinematics at a few targets and at many (the
    IK switches kernels at :data:`vimocap.ik.three_axis.VECTOR_ATAN2_MIN`), with and without a
    reference pose, the vMF sensor noise, the sampled ball joints' twists."""
    import numpy as np

    from vimocap.body.fk import forward_kinematics
    from vimocap.ik.three_axis import three_axis_ik
    from vimocap.manifold.reconstruct import reconstruct
    from vimocap.stats.orientation_noise import sample_rotation_noise

    scene = _scene()
    model, _cams, x0, X, _obs, _mapping, sensors = scene
    trk = _tracker(scene, "hybrid", "capsules")
    R, _ = forward_kinematics(model, x0[None])
    R_IS = np.stack([R[0, model.segment_index(s)] @ R_BS for _n, s, R_BS in sensors])
    for n in (1, 100):
        Rn = np.repeat(R_IS[None], n, axis=0)
        reconstruct(trk.split, np.tile(x0, (n, 1)), Rn, R_WI=np.eye(3))
        reconstruct(trk.split, np.tile(x0, (n, 1)), Rn, R_WI=np.eye(3), reference=x0)
        three_axis_ik(np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]),
                      np.tile(np.eye(3), (n, 1, 1)))
    sample_rotation_noise(np.eye(3), 0.05, size=(8, len(sensors)), rng=np.random.default_rng(0))
    trk.joint_quats(X)


#: The body shapes the tracker draws (``TrackerConfig.shape``).
SHAPES = ("capsules", "mesh")

#: name -> (function, the tracker shapes that use it). The workers take them in this order: the
#: calibration's heading search first (:data:`CALIBRATION_GROUPS`, so that it can start while
#: the rest compiles), the longest of the others early, so that none is left alone at the end.
#: The mesh tracker does not call the capsules (its RESULT's IoU and overlays draw its surface);
#: only the heading search does, where a session has no keypoints (:func:`wait_precompiled`
#: compiles them then).
GROUPS = {
    "inertial": (_group_inertial, SHAPES),
    "mesh_moving": (_group_mesh_moving, SHAPES[1:]),
    "capsules": (_group_capsules, SHAPES[:1]),
    "mesh_full": (_group_mesh_full, SHAPES[1:]),
    "capsules_moving": (_group_capsules_moving, SHAPES[:1]),
    "mesh_render": (_group_mesh_render, SHAPES[1:]),
}

#: What the calibration's heading search calls (:func:`vimocap.stages.calibrate.calibrate_session`).
CALIBRATION_GROUPS = ("inertial", "capsules")


def groups_for(shapes=SHAPES) -> list[str]:
    """The groups that tracking with any of ``shapes`` calls."""
    shapes = (shapes,) if isinstance(shapes, str) else tuple(shapes)
    bad = [s for s in shapes if s not in SHAPES]
    if bad:
        raise ValueError(f"shapes: expected some of {SHAPES}, got {bad}")
    return [name for name, (_f, used) in GROUPS.items() if set(used) & set(shapes)]


@dataclass
class PrecompileReport:
    """seconds: wall time; groups: name -> seconds in its worker; skipped: why nothing ran (every
    group already marked, no cache folder), or None."""

    seconds: float = 0.0
    groups: dict = field(default_factory=dict)
    skipped: str | None = None


def cache_folder() -> Path | None:
    """numba's cache folder (``NUMBA_CACHE_DIR``), or None where it caches beside the sources."""
    from numba.core import config

    folder = getattr(config, "CACHE_DIR", "")  # set from NUMBA_CACHE_DIR when numba loads
    return Path(folder) if folder else None


def _marker(folder: Path, name: str) -> Path:
    import numba

    # per numba version: another numba reads none of this cache's machine code
    return folder / MARKER / numba.__version__ / name


def _missing(shapes) -> list[str]:
    folder = cache_folder()
    names = groups_for(shapes)
    return names if folder is None else [n for n in names if not _marker(folder, n).is_file()]


def is_precompiled(shapes=SHAPES) -> bool:
    """Whether this cache folder holds every group that tracking with ``shapes`` calls (their
    markers)."""
    return cache_folder() is not None and not _missing(shapes)


def _run_group(job: tuple[str, int]) -> tuple[str, float, str | None]:
    """In a worker: compile group ``name`` at niceness increment ``nice``; (name, seconds, the
    error or None)."""
    name, nice = job
    from vimocap._runtime import configure_runtime

    configure_runtime()
    if nice and hasattr(os, "nice"):
        os.nice(nice)
    t0 = time.perf_counter()
    try:
        GROUPS[name][0]()
    except Exception as exc:  # reported by the parent, naming the group
        return name, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}"
    return name, time.perf_counter() - t0, None


def _pool(n: int):
    """``n`` worker processes, daemonic (an interpreter that exits, on an error of the work the
    compile was for, ends them rather than waiting for them), each a fresh interpreter (spawn:
    nothing compiled or locked inherited)."""
    return multiprocessing.get_context("spawn").Pool(n)


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def precompile_kernels(shapes=SHAPES, jobs: int | None = None, *, force: bool = False, nice: int = 0,
                       progress: bool = False) -> PrecompileReport:
    """Compile the groups of :data:`GROUPS` that tracking with ``shapes`` calls into the cache,
    ``jobs`` worker processes at a time (default: one per core, at most one per group); returns a
    :class:`PrecompileReport`. A group already marked is skipped (unless ``force``); nothing runs
    where numba has no cache folder to share (``report.skipped`` says why). nice: the workers'
    niceness increment (POSIX), to leave the cores to other work first. A group that fails raises
    here, naming it, and is not marked."""
    return _compile(groups_for(shapes) if force else _missing(shapes), jobs, nice, progress)


def _compile(names: list[str], jobs: int | None, nice: int, progress: bool) -> PrecompileReport:
    folder = cache_folder()
    if folder is None:
        return PrecompileReport(skipped="numba has no cache folder (NUMBA_CACHE_DIR) to share between processes")
    if not names:
        return PrecompileReport(skipped=f"already compiled (markers in {folder / MARKER})")
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs: expected a positive number of processes, got {jobs!r}")
    t0 = time.perf_counter()
    report = PrecompileReport()
    n = min(len(names), _cores() if jobs is None else jobs)
    log.info("compiling vimocap's numba kernels (%s) in %d processes: once per install, cached in %s",
             ", ".join(names), n, folder)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(names), desc="compile kernels", unit="group")
    try:
        with _pool(n) as pool:
            for name, seconds, error in pool.imap_unordered(_run_group, [(g, nice) for g in names]):
                if error is not None:
                    raise RuntimeError(f"precompile: kernel group {name!r} failed: {error}")
                report.groups[name] = seconds
                _marker(folder, name).parent.mkdir(parents=True, exist_ok=True)
                _marker(folder, name).write_text(f"{seconds:.1f} s\n", encoding="utf-8")
                if bar is not None:
                    bar.update()
    finally:
        if bar is not None:
            bar.close()
    report.seconds = time.perf_counter() - t0
    log.info("kernels compiled in %.0f s", report.seconds)
    return report


#: The compile started in the background by :func:`start_precompile`, by its shapes.
_BACKGROUND: dict = {}


def start_precompile(shapes=SHAPES, jobs: int | None = None, *, nice: int = 0) -> None:
    """:func:`precompile_kernels` in a background thread of this process; nothing where every
    group is marked or one such run is under way. :func:`wait_precompiled` waits for it. The
    thread is a daemon: a process that ends (on an error of its own work) does not wait for the
    compile. nice: the workers' niceness increment. Not by default, because a process cannot
    lower it again: workers niced to leave the cores to synthesis and detection first would
    also lose them to anything else running while the stages wait for them."""
    key = tuple(sorted(groups_for(shapes)))
    if key in _BACKGROUND or is_precompiled(shapes) or cache_folder() is None:
        return
    future: cf.Future = cf.Future()

    def run() -> None:
        try:
            future.set_result(precompile_kernels(shapes, jobs, nice=nice))
        except BaseException as exc:
            future.set_exception(exc)

    _BACKGROUND[key] = future
    threading.Thread(target=run, name="vimocap-precompile", daemon=True).start()


def wait_precompiled(shapes=SHAPES, *, groups=None, progress: bool = False) -> None:
    """Before a stage's first kernel call: wait until the groups it calls are compiled (``groups``:
    names of :data:`GROUPS`, e.g. :data:`CALIBRATION_GROUPS`; default every group of ``shapes``),
    by the background compile where one runs that makes them, else now, in parallel. A failure is
    logged, not raised: the stage then compiles what it needs itself, on its first calls, as it
    would without this."""
    if groups is None:
        needed = groups_for(shapes)
    else:
        needed = [check_choice(g, "groups", tuple(GROUPS)) for g in groups]
    try:
        folder = cache_folder()
        if folder is None:
            return

        def missing() -> list[str]:
            return [g for g in needed if not _marker(folder, g).is_file()]

        # only the background compiles that make a group still missing are waited for
        running = [f for key, f in _BACKGROUND.items() if not f.done() and set(key) & set(missing())]
        if running and missing():
            log.info("waiting for the kernels to compile (once per install)")
            while any(not f.done() for f in running) and missing():
                time.sleep(0.2)
        for f in _BACKGROUND.values():
            if f.done():
                f.result()  # re-raises a background failure: logged below, and the stages compile themselves
        _compile(missing(), None, 0, progress)
    except Exception as exc:  # a failed warm-up must not stop the work it was to speed up
        log.warning("precompiling the kernels failed (%s); they compile on their first calls instead", exc)
