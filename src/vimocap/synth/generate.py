"""``synthesize``: a complete synthetic capture session with its ground truth.

One call makes a session folder (``docs/session-format.md``) that looks like a real capture:

- ``videos/camK.mp4``: H.264 video (960x540 at 50 fps by default) of a shaded capsule body in a
  cluttered room under changing light (:mod:`vimocap.synth.scene`), with an AAC audio track:
  the shared speech soundtrack plus a clap, delayed, reverberated and noisy per camera
  (:mod:`vimocap.synth.audio`);
- ``masks/camK/NNNNNN.png``: the ground-truth silhouette of every frame (0/255);
- ``calibration/cameras.toml``: the true camera calibration (vimocap TOML);
- ``imu/``: ten sensors as Xsens text exports, an OpenSense ``.sto`` and a raw CSV
  (:mod:`vimocap.synth.imus`);
- ``subject/model.toml``: the body model;
- ``ground_truth/truth.npz`` + ``truth.toml``: poses and joint positions at every camera frame
  and IMU sample, the true time offsets, clap time and position, ``R_WI`` and ``R_BS``.

Timeline. Scene time 0 is the start of the clap prelude (:mod:`vimocap.synth.motion`); the
clip plays until scene time ``duration``. Every camera, and the IMUs' shared clock, starts
recording at its own random moment up to ``max_offset`` seconds before scene time 0 and stops at
its own moment up to ``max_tail`` seconds after ``duration``; the subject stands still before
the prelude. Camera ``cam0`` is the reference: the session timeline is cam0's media clock, and
the true offsets follow the sync convention ``t_ref = t_k + offset_k``
(``offset_k = start_k - start_0``; the same for the IMU clock). Cameras are not genlocked:
camera k's frame n shows the subject at scene time ``start_k + n / fps``.

Determinism: every random choice comes from ``numpy.random.SeedSequence(seed)`` spawned into one
stream per component (motion, rig, placement, IMU noise, IMU files, soundtrack, each camera), so
a seed always gives the same session (same decoded frames and samples; container metadata aside).

The folder is built in a temporary folder beside ``out_dir``, validated with
:func:`vimocap.session.load_session`, then renamed into place.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import queue
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vimocap._files import to_plain
from vimocap._validate import check_choice, check_int
from tqdm import tqdm

from vimocap import __version__
from vimocap.body import joint_positions, save_model, standing_height
from vimocap.body.retarget import UP_AXES
from vimocap.geometry import geodesic_angle
from vimocap.session import _toml
from vimocap.session import (
    CameraEntry,
    GroundTruthFiles,
    ImuEntry,
    ImuFiles,
    Rates,
    Session,
    Subject,
    load_session,
    save_session,
)
from vimocap.synth.audio import AudioConfig, camera_track, scene_soundtrack
from vimocap.synth.clips import resolve_motion
from vimocap.synth.imus import ImuConfig, make_placements, simulate_imus, write_imu_files
from vimocap.synth.motion import ClapConfig, PathConfig, build_scene_motion
from vimocap.synth.rig import RigConfig, make_rig
from vimocap.synth.scene import FrameRenderer, SceneConfig, make_appearance, make_background, make_lighting, scene_light
from vimocap.synth.outdoor import OutdoorConfig
from vimocap.synth.skin_imus import SkinImuConfig
from vimocap.synth.video import VideoWriter
from vimocap.body.mesh import GARMENTS
from vimocap.vision.calib_io import save_calibration

logger = logging.getLogger(__name__)

__all__ = ["SynthConfig", "synthesize", "REFERENCE_CAMERA", "MASK_PNG_PARAMS", "BODIES"]

#: The camera whose clock is the session timeline.
REFERENCE_CAMERA = "cam0"
#: Bodies a session can show.
BODIES = ("capsules", "human")
#: Where the capture takes place.
SETTINGS = ("room", "outdoor")
#: PNG options of the masks: no row filter, zlib level 1 with run-length strategy (8-bit
#: greyscale: a 0/255 mask is long runs, so the files stay small and are written faster than
#: with OpenCV's default adaptive filters).
MASK_PNG_PARAMS = (cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE, cv2.IMWRITE_PNG_COMPRESSION, 1,
                   cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE)

_STREAMS = ("motion", "rig", "placement", "imu_noise", "imu_files", "soundtrack", "timing", "scene", "cameras")


@dataclass(frozen=True)
class SynthConfig:
    """Everything that defines a synthetic session (plus ``seed``).

    motion: built-in clip name or a DeepMimic/BVH path (:func:`vimocap.synth.clips.resolve_motion`).
    bvh_up: the up axis of a BVH motion that is retargeted, ``"auto"`` (from its skeleton), ``"y"``
    or ``"z"``.
    duration: scene seconds from the start of the clap prelude to the end of the action.
    cameras, width, height, fps: the rig (more rig options: ``rig``). seed: the random seed.
    imu_rate: IMU sample rate, Hz. align_world: ``R_WI = I``. orientation_noise_deg: RMS of
    the IMU orientation noise, degrees. mounting_jitter_deg: RMS error of the nominal ``R_BS``.
    max_offset: recordings start up to this long before scene time 0, s. max_tail: and stop up
    to this long after ``duration``, s. path, path_radius: see :class:`~vimocap.synth.motion.PathConfig`.
    loop: repeat the clip (None: as the clip says). audio_rate: Hz. crf, preset: x264 quality.
    rig, scene, audio, imu, clap: full option sets; ``rig``/``imu`` None means built from the
    fields above. name: session name (default ``synth-<motion>-seed<seed>``). keypoints: write
    synthetic COCO-17 detections per camera (:mod:`vimocap.synth.detections`) with
    ``keypoint_noise_px`` RMS pixel noise per axis.
    body: ``"human"`` (a MakeHuman person, default, :mod:`vimocap.synth.human`; masks, keypoints
    and the body model go to ``ground_truth/`` only and the IMUs sit on the skin,
    :mod:`vimocap.synth.skin_imus`) or ``"capsules"`` (the tracker's own capsule model, its true
    masks, keypoints and model named by the session: the old self-rendered benchmark).
    person: MakeHuman person 0..5 (:data:`vimocap.body.mesh.PERSON_NAMES`, default 1,
    ``F2_average``). garment: ``none``, ``tights`` or ``skirt``. motion_blur: renders averaged per
    frame (1: none), over ``shutter`` frame periods. skin_imu: magnetic disturbances and clock
    drift of the skin IMUs (:class:`~vimocap.synth.skin_imus.SkinImuConfig`). setting:
    ``"room"`` (default) or ``"outdoor"`` (:mod:`vimocap.synth.outdoor`: swaying foliage, sun
    and clouds, hard shadows, a passer-by; options in ``outdoor``). The last seven apply to
    ``body="human"`` only.
    """

    motion: str = "walk"
    bvh_up: str = "auto"
    duration: float = 10.0
    cameras: int = 4
    seed: int = 0
    width: int = 960
    height: int = 540
    fps: float = 50.0
    imu_rate: float = 100.0
    align_world: bool = False
    orientation_noise_deg: float = 2.5
    mounting_jitter_deg: float = 2.0
    max_offset: float = 2.5
    max_tail: float = 0.4
    path: str = "auto"
    path_radius: float = 1.3
    loop: bool | None = None
    audio_rate: int = 48000
    crf: int = 20
    preset: str = "veryfast"
    rig: RigConfig | None = None
    scene: SceneConfig = field(default_factory=SceneConfig)
    audio: AudioConfig | None = None
    imu: ImuConfig | None = None
    clap: ClapConfig = field(default_factory=ClapConfig)
    name: str | None = None
    keypoints: bool = True
    keypoint_noise_px: float = 2.0
    body: str = "human"
    person: int = 1
    garment: str = "none"
    motion_blur: int = 1
    shutter: float = 0.5
    skin_imu: SkinImuConfig = field(default_factory=SkinImuConfig)
    setting: str = "room"
    outdoor: OutdoorConfig = field(default_factory=OutdoorConfig)

    def __post_init__(self) -> None:
        check_choice(self.setting, "SynthConfig.setting", SETTINGS)
        if self.setting == "outdoor" and self.body != "human":
            raise ValueError(f"SynthConfig.setting: 'outdoor' is for body='human' only, got body={self.body!r}")
        if not isinstance(self.outdoor, OutdoorConfig):
            raise ValueError(f"SynthConfig.outdoor: expected an OutdoorConfig, got {type(self.outdoor).__name__}")
        check_choice(self.body, "SynthConfig.body", BODIES)
        check_int(self.person, "SynthConfig.person (a MakeHuman person index)", 0, 5)
        check_choice(self.garment, "SynthConfig.garment", GARMENTS)
        mb = self.motion_blur
        check_int(mb, "SynthConfig.motion_blur (renders per frame, 1: none)", 1, 16)
        if not (isinstance(self.shutter, (int, float)) and 0.0 <= self.shutter <= 1.0):
            raise ValueError(f"SynthConfig.shutter: expected a fraction of the frame period in [0, 1], "
                             f"got {self.shutter!r}")
        if self.body == "capsules" and (mb != 1 or self.garment != "none"):
            raise ValueError(f"SynthConfig.motion_blur, garment: only for body='human', got motion_blur={mb!r}, "
                             f"garment={self.garment!r} with body='capsules'")
        if not isinstance(self.skin_imu, SkinImuConfig):
            raise ValueError(f"SynthConfig.skin_imu: expected a SkinImuConfig, got {type(self.skin_imu).__name__}")
        if not isinstance(self.motion, (str, os.PathLike)):
            raise ValueError(f"SynthConfig.motion: expected a clip name or path, got {self.motion!r}")
        check_choice(self.bvh_up, "SynthConfig.bvh_up", UP_AXES)
        check_int(self.seed, "SynthConfig.seed", 0)
        d = self.duration
        if not (isinstance(d, (int, float)) and math.isfinite(d) and self.clap.lead + 0.2 <= d <= 3600):
            raise ValueError(f"SynthConfig.duration: expected seconds in [{self.clap.lead + 0.2:g}, 3600] (the clap "
                             f"prelude takes {self.clap.lead:g} s), got {d!r}")
        for f, lo in (("max_offset", 0.1), ("max_tail", 0.0)):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= 60):
                raise ValueError(f"SynthConfig.{f}: expected seconds in [{lo}, 60], got {v!r}")
        check_int(self.crf, "SynthConfig.crf", 0, 51)
        self.rig_config()  # validates cameras, width, height, fps
        self.imu_config()
        self.audio_config()
        PathConfig(path=self.path, radius=self.path_radius)

    def rig_config(self) -> RigConfig:
        if self.rig is not None:
            return self.rig
        return RigConfig(cameras=self.cameras, width=self.width, height=self.height, fps=float(self.fps),
                         align_world=bool(self.align_world))

    def imu_config(self) -> ImuConfig:
        if self.imu is not None:
            return self.imu
        return ImuConfig(rate_hz=float(self.imu_rate), orientation_noise_deg=float(self.orientation_noise_deg),
                         mounting_jitter_deg=float(self.mounting_jitter_deg))

    def audio_config(self) -> AudioConfig:
        return self.audio if self.audio is not None else AudioConfig(rate=int(self.audio_rate))

    @property
    def session_name(self) -> str:
        if self.name is not None:
            return self.name
        stem = Path(str(self.motion)).stem if not str(self.motion).isidentifier() else str(self.motion)
        return f"synth-{stem}-seed{self.seed}"


def _plain(value):
    """Config values as TOML data (dataclasses -> tables, tuples -> arrays, None/inf dropped)."""
    return to_plain(value, drop_none=True)


def _streams(seed: int, n_cameras: int) -> dict:
    ss = np.random.SeedSequence(int(seed))
    kids = ss.spawn(len(_STREAMS))
    out: dict = {name: np.random.default_rng(k) for name, k in zip(_STREAMS, kids)}  # and "camera": a list
    out["camera"] = [np.random.default_rng(k) for k in kids[-1].spawn(n_cameras)]
    return out


_DONE = object()


def _in_thread(iterable, maxsize: int = 6):
    """Iterate ``iterable`` in a worker thread (bounded queue), so producing the next item
    (the numba renderer, which releases the GIL) overlaps with consuming this one (x264,
    PNG). Items keep their order; an exception in the worker is raised here."""
    q: queue.Queue = queue.Queue(maxsize=maxsize)
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for item in iterable:
                if not put(item):
                    return
            put(_DONE)
        except BaseException as exc:  # re-raised in the consumer
            put(exc)

    th = threading.Thread(target=work, name="vimocap-synth-render", daemon=True)
    th.start()
    try:
        while True:
            item = q.get()
            if item is _DONE:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        th.join()


def _write_mask(path: Path, mask: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", mask, list(MASK_PNG_PARAMS))
    if not ok:
        raise ValueError(f"{path}: could not encode the mask as PNG")
    path.write_bytes(buf.tobytes())


def _check_replaceable_session(out: Path) -> None:
    """``overwrite`` replaces a whole folder: only one that is a vimocap session (its ``session.toml``
    of format ``vimocap.session``), never a folder of other files."""
    import tomllib

    from vimocap.session.format import FORMAT_NAME, SESSION_FILE

    path = out / SESSION_FILE
    fmt = None
    if path.is_file():
        try:
            fmt = tomllib.loads(path.read_text(encoding="utf-8")).get("format")
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            fmt = None
    if fmt != FORMAT_NAME:
        raise ValueError(f"out_dir: {out} is not a vimocap session folder (no {SESSION_FILE} of format "
                         f"{FORMAT_NAME!r}); overwrite replaces only a session: refusing to delete it, choose "
                         f"another folder")


def _prepare_out(out_dir, overwrite: bool) -> Path:
    try:
        out = Path(os.fspath(out_dir))
    except TypeError:
        raise ValueError(f"out_dir: expected a folder path, got {type(out_dir).__name__}") from None
    if out.exists():
        if not out.is_dir():
            raise ValueError(f"out_dir: {out} exists and is not a folder")
        if any(out.iterdir()):
            if not overwrite:
                raise ValueError(f"out_dir: {out} exists and is not empty (pass overwrite=True to replace it)")
            _check_replaceable_session(out)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"out_dir: the parent folder {parent} does not exist")
    return out


def _move_into_place(tmp: Path, out: Path) -> None:
    if out.exists():
        backup = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
        backup.rmdir()
        os.rename(out, backup)
        try:
            os.rename(tmp, out)
        except BaseException:
            os.rename(backup, out)
            raise
        shutil.rmtree(backup, ignore_errors=True)
    else:
        os.rename(tmp, out)


def synthesize(config: SynthConfig, out_dir, *, overwrite: bool = False, progress: bool = True,
               timings: dict | None = None) -> Session:
    """Generate a synthetic session into ``out_dir`` (see the module docstring); returns the
    loaded, validated :class:`~vimocap.session.Session`.

    out_dir: the session folder to create (must not exist or be empty, unless ``overwrite``).
    progress: show a tqdm progress bar over the frames. timings: if a dict, it is filled with
    the seconds each stage took (for benchmarks).
    Raises ValueError for bad configuration or an unusable ``out_dir``; nothing is left behind
    on failure.
    """
    if not isinstance(config, SynthConfig):
        raise ValueError(f"config: expected a SynthConfig, got {type(config).__name__}")
    out = _prepare_out(out_dir, overwrite)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent if str(out.parent) else "."))
    try:
        session = _build(config, tmp, progress, timings if timings is not None else {})
        _move_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dataclasses.replace(session, folder=out)


def _build(cfg: SynthConfig, root: Path, progress: bool, timings: dict) -> Session:
    clock = time.perf_counter
    t_all = clock()
    rig_cfg, imu_cfg, audio_cfg = cfg.rig_config(), cfg.imu_config(), cfg.audio_config()
    K = rig_cfg.cameras
    rs = _streams(cfg.seed, K)
    names = [f"cam{k}" for k in range(K)]

    # ---------------------------------------------------------------- timeline
    g = rs["timing"]
    cam_start = -g.uniform(0.1, cfg.max_offset, K)
    cam_stop = cfg.duration + g.uniform(0.0, cfg.max_tail, K)
    imu_start = -float(g.uniform(0.1, cfg.max_offset))
    imu_stop = cfg.duration + float(g.uniform(0.0, cfg.max_tail))
    fps = float(rig_cfg.fps)
    n_frames = [int(math.floor((cam_stop[k] - cam_start[k]) * fps)) + 1 for k in range(K)]
    n_imu = int(math.floor((imu_stop - imu_start) * imu_cfg.rate_hz)) + 1
    t_lo = min(float(cam_start.min()), imu_start) - 0.2
    t_hi = max(float(cam_stop.max()), imu_stop) + 0.2

    # ---------------------------------------------------------------- motion
    t0 = clock()
    mot = resolve_motion(cfg.motion, bvh_up=cfg.bvh_up)
    model = mot.model
    scene = build_scene_motion(model, mot.trajectory, t_lo, t_hi, clap=cfg.clap,
                               path=PathConfig(path=cfg.path, radius=cfg.path_radius), loop=cfg.loop, rng=rs["motion"])
    human = cfg.body == "human"
    probe_t = np.arange(t_lo, t_hi, 0.05)
    retarget = None
    if human:
        from vimocap.body.mesh import load_human
        from vimocap.synth.retarget import HumanRetarget

        retarget = HumanRetarget(model, load_human(cfg.person), scene.poses_at(probe_t))
    timings["motion"] = clock() - t0

    # ---------------------------------------------------------------- rig
    t0 = clock()
    body_pts = joint_positions(model, scene.poses_at(probe_t))
    if retarget is not None:  # human: keep the person's own head top and feet in view too
        body_pts = np.concatenate([body_pts, retarget.mesh_joints(retarget.pose(scene.poses_at(probe_t)))], axis=1)
    rig = make_rig(rig_cfg, body_pts, rs["rig"])
    cams = list(rig.cameras)
    R_WI = rig.R_WI
    timings["rig"] = clock() - t0

    # ---------------------------------------------------------------- IMUs
    t0 = clock()
    nominal, true = make_placements(model, imu_cfg.mounting_jitter_deg, rs["placement"])
    skin_info = None
    if retarget is not None:  # human
        from vimocap.synth.skin_imus import place_on_skin, simulate_skin_imus

        skin = place_on_skin(retarget, true)
        # what the session states: the planned spots, flat on the skin (the true ones add the jitter)
        nominal = tuple(s_.placement() for s_ in place_on_skin(retarget, nominal))
        clean, noisy, skin_info = simulate_skin_imus(retarget, scene, skin, R_WI, imu_start, n_imu, imu_cfg,
                                                     cfg.skin_imu, rs["imu_noise"])
    else:
        clean, noisy = simulate_imus(model, scene, true, R_WI, imu_start, n_imu, imu_cfg, rs["imu_noise"])
    (root / "imu").mkdir()
    imu_files = write_imu_files(root / "imu", noisy, imu_cfg.rate_hz, rs["imu_files"])
    timings["imus"] = clock() - t0

    # ---------------------------------------------------------------- audio source
    t0 = clock()
    sound = scene_soundtrack(t_lo - 0.5, t_hi, scene.clap_time, audio_cfg, rs["soundtrack"])
    timings["soundtrack"] = clock() - t0

    # ---------------------------------------------------------------- calibration, subject
    (root / "calibration").mkdir()
    save_calibration(root / "calibration" / "cameras.toml", cams,
                     metadata={"source": "vimocap.synth (ground truth)", "seed": int(cfg.seed)})
    (root / "ground_truth").mkdir()
    if human:  # the true body is ground truth only: the session names no model
        save_model(model, root / "ground_truth" / "subject_model.toml")
        masks_root = root / "ground_truth" / "masks"
        kp_root = root / "ground_truth" / "keypoints"
    else:
        (root / "subject").mkdir()
        save_model(model, root / "subject" / "model.toml")
        masks_root = root / "masks"
        kp_root = root / "keypoints"

    # ---------------------------------------------------------------- cameras
    (root / "videos").mkdir()
    masks_root.mkdir()
    room_half = max(float(np.linalg.norm(c.center_W[:2] - rig.target_W[:2])) for c in cams) + cfg.scene.room_margin
    room_seed = int(rs["scene"].integers(0, 2 ** 63))
    if human:
        from vimocap.synth.human import HumanFrameRenderer, make_human_appearance

        human_look = make_human_appearance(rs["scene"])
    else:
        capsule_look = make_appearance(model, rs["scene"])
    outdoor_info = None
    if cfg.setting == "outdoor":
        from vimocap.synth.outdoor import cloud_cover, make_outdoor_view, sun_direction

        # streams of their own: the room's sessions keep every other output
        g_out = np.random.default_rng([int(cfg.seed), 20])
        oc = cfg.outdoor
        sun = sun_direction(g_out)
        cloud_seed = int(g_out.integers(0, 2 ** 63))
        scene_cfg = dataclasses.replace(cfg.scene, light_W=(float(sun[0]), float(sun[1]), float(sun[2])))
        cam_dist = max(float(np.linalg.norm(c.center_W[:2] - rig.target_W[:2])) for c in cams)
        passer = None
        outdoor_info = {"sun_W": [float(v) for v in sun], "tree_line_radius_m": 0.0}
        if oc.passer_by:
            from vimocap.body.mesh import load_human
            from vimocap.synth.human import PasserBy
            from vimocap.synth.retarget import HumanRetarget

            lead = 5.0  # the passer-by's clap prelude lies before every recording
            # behind the subject as one camera sees it, walking across its view
            seen_by = int(g_out.integers(0, K))
            n_dir = rig.target_W[:2] - cams[seen_by].center_W[:2]
            n_dir = n_dir / np.linalg.norm(n_dir)
            h = math.atan2(n_dir[1], n_dir[0]) + (math.pi / 2 if g_out.random() < 0.5 else -math.pi / 2)
            D = oc.passer_distance + float(np.linalg.norm(rig.target_W[:2] - cams[seen_by].center_W[:2]))
            c_p = rig.target_W[:2] + D * n_dir
            pm = build_scene_motion(model, mot.trajectory, min(t_lo + lead, 0.0), t_hi + lead, clap=cfg.clap,
                                    path=PathConfig(path="straight", heading=h, centre=(float(c_p[0]), float(c_p[1]))),
                                    loop=True, rng=g_out)
            p_person = 4 if cfg.person != 4 else 1

            def passer_poses(t, _pm=pm, _lead=lead):
                return _pm.poses_at(np.asarray(t) + _lead)

            prt = HumanRetarget(model, load_human(p_person), passer_poses(probe_t))
            passer = PasserBy(prt, passer_poses, make_human_appearance(g_out))
            travel = np.linalg.norm(np.diff(passer_poses(np.array([t_lo, t_hi]))[:, :2], axis=0))
            outdoor_info["passer_by"] = {"person": p_person, "behind_for": names[seen_by],
                                         "heading_deg": math.degrees(h), "distance_m": D,
                                         "centre_W": [float(v) for v in c_p], "travel_m": float(travel)}
            tree_r = max(cam_dist + 4.0, math.hypot(D, 0.5 * travel) + 1.0)
        else:
            tree_r = cam_dist + 4.0
        outdoor_info["tree_line_radius_m"] = float(tree_r)
    light_seed = int(rs["scene"].integers(0, 2 ** 63))
    audio_info = []
    cam_truth = {}
    mesh_truth = {}
    t_render = t_audio = 0.0
    bar = tqdm(total=sum(n_frames), unit="frame", desc="synth", disable=not progress, leave=False)
    try:
        for k, cam in enumerate(cams):
            gk = rs["camera"][k]
            scene_t = cam_start[k] + np.arange(n_frames[k]) / fps
            poses = scene.poses_at(scene_t)
            ta = clock()
            n_audio = int(round(n_frames[k] / fps * audio_cfg.rate))
            dist = float(np.linalg.norm(cam.center_W - scene.clap_position_W))
            samples, info = camera_track(sound, float(cam_start[k]), n_audio, dist, audio_cfg, gk)
            audio_info.append(info)
            t_audio += clock() - ta
            tr = clock()
            # the room's textures come from one seed: every camera sees the same room
            if cfg.setting == "outdoor":
                view = make_outdoor_view(cam, oc, tree_r, rig.target_W, sun, scene_cfg.ambient,
                                         np.random.default_rng(room_seed))
                bg = view.background
            else:
                bg = make_background(cam, cfg.scene, room_half, rig.target_W, np.random.default_rng(room_seed))
            lighting = make_lighting(scene_t, scene_light(scene_t, cfg.scene, np.random.default_rng(light_seed)),
                                     cfg.scene, gk)
            if cfg.setting == "outdoor":
                assert retarget is not None  # outdoor is for body="human" only
                cover = cloud_cover(scene_t, oc, np.random.default_rng(cloud_seed))
                lighting = dataclasses.replace(lighting, gain=lighting.gain * (1.0 - oc.cloud_dim * cover)[:, None])
                renderer = HumanFrameRenderer(retarget, cam, bg, human_look, scene_cfg, gk, garment=cfg.garment,
                                              blur_samples=cfg.motion_blur, shutter=cfg.shutter, outdoor=view,
                                              passer_by=passer)
                frames = renderer.render(scene_t, scene.poses_at, lighting, fps, oc.shadow_strength * (1.0 - cover))
            elif retarget is not None:  # human
                renderer = HumanFrameRenderer(retarget, cam, bg, human_look, cfg.scene, gk, garment=cfg.garment,
                                              blur_samples=cfg.motion_blur, shutter=cfg.shutter)
                frames = renderer.render(scene_t, scene.poses_at, lighting, fps)
            else:
                frames = FrameRenderer(model, cam, bg, capsule_look, cfg.scene, gk).render(poses, lighting)
            mask_dir = masks_root / cam.name
            mask_dir.mkdir()
            with VideoWriter(root / "videos" / f"{cam.name}.mp4", cam.width, cam.height, fps, samples,
                             audio_cfg.rate, crf=cfg.crf, preset=cfg.preset) as writer:
                for n, (frame, mask) in enumerate(_in_thread(frames)):
                    writer.write(frame)
                    _write_mask(mask_dir / f"{n:06d}.png", mask)
                    bar.update(1)
            t_render += clock() - tr
            cam_truth[cam.name] = (scene_t, poses)
            if retarget is not None:  # human: noise-free detections of the person's own joints, as ground truth
                from vimocap.synth.detections import coco_detections_from_points, write_coco_detections
                from vimocap.synth.retarget import COCO_FROM_MESH, MESH_JOINTS

                mj = retarget.mesh_joints(retarget.pose(poses))
                mesh_truth[cam.name] = mj
                order = [list(MESH_JOINTS).index(COCO_FROM_MESH[n]) for n in COCO_FROM_MESH]
                kp_root.mkdir(exist_ok=True)
                det = coco_detections_from_points(cam, mj[:, order], np.random.default_rng([int(cfg.seed), 17, k]),
                                                  noise_px=0.0, dropout=0.0)
                write_coco_detections(kp_root / f"{cam.name}.json", det)
            elif cfg.keypoints:
                from vimocap.synth.detections import coco_detections, write_coco_detections

                kp_root.mkdir(exist_ok=True)
                # a stream of its own: sessions made before keypoints existed keep every other output
                det = coco_detections(model, cam, poses, np.random.default_rng([int(cfg.seed), 17, k]),
                                      noise_px=float(cfg.keypoint_noise_px))
                write_coco_detections(kp_root / f"{cam.name}.json", det)
    finally:
        bar.close()
    timings["audio_tracks"] = t_audio
    timings["render_encode"] = t_render

    # ---------------------------------------------------------------- ground truth
    t0 = clock()
    ref0 = float(cam_start[0])
    offsets = {n: float(cam_start[k] - ref0) for k, n in enumerate(names)}
    imu_offset = float(imu_start - ref0)
    arrays = {
        "camera_names": np.array(names), "dof_names": np.array(model.dof_names),
        "joint_names": np.array(model.joint_position_names), "sensor_names": np.array(noisy.names),
        "camera_offsets": np.array([offsets[n] for n in names]), "camera_starts_scene": np.asarray(cam_start),
        "imu_offset": np.float64(imu_offset), "imu_start_scene": np.float64(imu_start),
        "clap_time_ref": np.float64(scene.clap_time - ref0), "clap_time_scene": np.float64(scene.clap_time),
        "clap_position_W": np.asarray(scene.clap_position_W),
        "clap_onset_audio": np.array([a["clap_onset"] for a in audio_info]),
        "audio_delay": np.array([a["delay"] for a in audio_info]),
        "R_WI": R_WI, "R_BS": np.stack([p.R_BS for p in true]), "R_BS_nominal": np.stack([p.R_BS for p in nominal]),
        "position_B": np.stack([p.position_B for p in true]),
        "imu_times": clean.times, "imu_times_ref": clean.times + imu_offset,
    }
    for name, (scene_t, poses) in cam_truth.items():
        arrays[f"frame_times_{name}"] = scene_t - ref0
        arrays[f"poses_{name}"] = poses
        arrays[f"joints_{name}"] = joint_positions(model, poses)
    arrays["frame_times_ref"] = arrays[f"frame_times_{REFERENCE_CAMERA}"]
    arrays["poses_ref"] = arrays[f"poses_{REFERENCE_CAMERA}"]
    arrays["joints_ref"] = arrays[f"joints_{REFERENCE_CAMERA}"]
    poses_imu = scene.poses_at(imu_start + clean.times)
    arrays["poses_imu"] = poses_imu
    arrays["joints_imu"] = joint_positions(model, poses_imu)
    arrays["q_IS_true_wxyz"] = clean.q_IS_wxyz
    arrays["acc_true"] = clean.acc_S
    arrays["gyr_true"] = clean.gyr_S
    if retarget is not None and skin_info is not None:  # human
        from vimocap.synth.retarget import MESH_JOINTS, MESH_TO_TRACKER_JOINTS

        # the IMU clock drifts: sample k was taken at skin_info["scene_times"][k]
        arrays["imu_times_ref"] = skin_info["scene_times"] - ref0
        arrays["imu_scene_times"] = skin_info["scene_times"]
        poses_imu = scene.poses_at(skin_info["scene_times"])
        arrays["poses_imu"] = poses_imu
        arrays["joints_imu"] = joint_positions(model, poses_imu)
        arrays["mesh_joint_names"] = np.array(list(MESH_JOINTS))
        arrays["mesh_to_tracker_mesh"] = np.array(list(MESH_TO_TRACKER_JOINTS))
        arrays["mesh_to_tracker_joint"] = np.array(list(MESH_TO_TRACKER_JOINTS.values()))
        for name, mj in mesh_truth.items():
            arrays[f"mesh_joints_{name}"] = mj
        arrays["mesh_joints_ref"] = mesh_truth[REFERENCE_CAMERA]
        arrays["mesh_joints_imu"] = retarget.mesh_joints(retarget.pose(poses_imu))
        arrays["imu_position_W"] = skin_info["positions_W"]
        arrays["imu_heading_error"] = skin_info["heading_error"]
        arrays["skin_triangle"] = np.array([s_.triangle for s_ in skin])
        arrays["skin_bary"] = np.stack([s_.bary for s_ in skin])
        arrays["R_BS"] = np.stack([s_.R_BS0 for s_ in skin])
        arrays["position_B"] = np.stack([s_.position_B0 for s_ in skin])
    np.savez_compressed(root / "ground_truth" / "truth.npz", **arrays)
    mount_err = np.degrees(geodesic_angle(np.stack([p.R_BS for p in nominal]), arrays["R_BS"]))
    summary = {
        "format": "vimocap.synth.truth", "version": 1,
        "reference_camera": REFERENCE_CAMERA,
        "timeline": "t_ref = t_k + offset_k; t_ref is cam0's media time; scene time = t_ref + scene_offset",
        "scene_offset": ref0,
        "camera_offsets": offsets, "imu_offset": imu_offset,
        "clap": {"time_ref": float(scene.clap_time - ref0), "time_scene": float(scene.clap_time),
                 "position_W": [float(v) for v in scene.clap_position_W],
                 "onset_in_camera_audio": {n: float(a["clap_onset"]) for n, a in zip(names, audio_info)}},
        "sound_source_W": [float(v) for v in scene.clap_position_W],
        "speed_of_sound": float(audio_cfg.speed_of_sound),
        "audio": {n: {k: float(v) for k, v in a.items()} for n, a in zip(names, audio_info)},
        "R_WI": R_WI.tolist(), "R_WI_heading_deg": float(math.degrees(math.atan2(R_WI[1, 0], R_WI[0, 0]))),
        "R_BS": {p.name: p.R_BS.tolist() for p in true},
        "mounting_error_deg": {p.name: float(e) for p, e in zip(true, mount_err)},
        "frames": {n: int(c) for n, c in zip(names, n_frames)}, "imu_samples": int(n_imu),
        "motion": {"name": mot.name, "source": mot.source, "path": scene.path,
                   "heading_deg": float(math.degrees(scene.heading))},
        "config": _plain(cfg),
        "arrays": "truth.npz",
    }
    if retarget is not None and skin_info is not None:  # human
        mh = retarget.human
        summary["body"] = {
            "kind": "human", "person": int(mh.person), "name": mh.name, "height_m": float(mh.height_m),
            "garment": cfg.garment, "source": mh.source, "model": "subject_model.toml",
            "masks": "masks", "keypoints": "keypoints",
            "note": "poses_*/joints_* are the clip's skeleton; mesh_joints_* the rendered body's rig joints",
            "imu_clock_drift_ppm": float(cfg.skin_imu.clock_drift_ppm),
            "magnetic_disturbances": [{"sensor": noisy.names[e["sensor"]], "start_imu_clock": e["start"],
                                       "duration": e["duration"], "peak_deg": e["peak_deg"]}
                                      for e in skin_info["events"]],
        }
        summary["R_BS"] = {p.name: s_.R_BS0.tolist() for p, s_ in zip(true, skin)}
        if outdoor_info is not None:
            summary["body"]["outdoor"] = outdoor_info

    (root / "ground_truth" / "truth.toml").write_text(
        "# Ground truth of a vimocap synthetic session (docs/session-format.md).\n" + _toml.dumps(summary),
        encoding="utf-8")
    timings["ground_truth"] = clock() - t0

    # ---------------------------------------------------------------- session.toml
    if retarget is not None:  # human: no masks, keypoints or model: what a real capture has
        cam_entries = tuple(CameraEntry(c.name, f"videos/{c.name}.mp4", "calibration/cameras.toml", fps)
                            for c in cams)
        subject = Subject(height=round(float(retarget.human.height_m), 4))
    else:
        cam_entries = tuple(CameraEntry(c.name, f"videos/{c.name}.mp4", "calibration/cameras.toml", fps,
                                        masks=f"masks/{c.name}",
                                        keypoints=f"keypoints/{c.name}.json" if cfg.keypoints else None)
                            for c in cams)
        subject = Subject(height=float(standing_height(model)), model="subject/model.toml")
    imu_entries = tuple(ImuEntry(p.name, p.segment, f"imu/{imu_files['sensors'][p.name]}", p.role, "xsens_txt",
                                 p.R_BS, p.position_B) for p in nominal)
    session = Session(
        name=cfg.session_name, cameras=cam_entries, imus=imu_entries,
        rates=Rates(imu_hz=float(imu_cfg.rate_hz), camera_fps=fps, audio_hz=float(audio_cfg.rate)),
        subject=subject,
        imu_files=ImuFiles(orientations=f"imu/{imu_files['orientations']}", raw=f"imu/{imu_files['raw']}"),
        ground_truth=GroundTruthFiles("ground_truth/truth.toml", "ground_truth/truth.npz"),
        metadata={"generator": f"vimocap.synth {__version__}", "seed": int(cfg.seed), "motion": str(cfg.motion),
                  "duration": float(cfg.duration)},
    )
    save_session(session, root)
    loaded = load_session(root)
    timings["total"] = clock() - t_all
    logger.info("synthesized %s: %d cameras x %s frames, %d IMU samples in %.1f s", cfg.session_name, K, n_frames,
                n_imu, timings["total"])
    return loaded
