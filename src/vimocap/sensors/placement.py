"""IMU placement: which segment each sensor is strapped to, where, and how it is turned.

An :class:`ImuPlacement` fixes one sensor ``S`` rigidly on one body segment ``B``: its mounting
rotation ``R_BS`` (sensor frame to segment frame) and the position of its origin in the segment
frame, on the skin (the surface of the segment's capsules). :func:`default_placement` gives the
paper's ten sensors (Pons-Moll et al. 2011, supplement section 2): five *tracking* sensors on the
back and the lower limbs (sacrum, both shanks, both forearms near the wrist) and five *validation*
sensors on the chest and the upper limbs (sternum, both upper arms, both thighs). "Lower" and
"upper" limbs are the distal and proximal segments of arms and legs: five and five, and the
supplement's inverse kinematics solves the shoulder from a forearm sensor with the elbow active.

Sensor axes follow the Xsens MTw/MTx housing: ``z_S`` is the normal of the base plate, pointing out
of the skin; ``x_S`` lies along the long side of the housing. The default mounting adds a few
degrees of arbitrary rotation per sensor (straps are never exactly aligned), so no ``R_BS`` is
accidentally the identity or a signed permutation.

Convention: ``R_BS`` maps sensor coordinates to segment coordinates (``v_B = R_BS @ v_S``); with
the IMU global frame ``I`` and world ``W`` (docs/design.md §3)
``R_WI @ R_IS(t) = R_WB_k(x(t)) @ R_BS``. Positions in metres in the segment frame (origin = the
segment's joint centre), angles in radians.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from vimocap._validate import as_rng, check_choice, check_exact_shape, check_int, check_unique_names
from vimocap._validate import readonly as _readonly
from vimocap.body.model import BodyModel
from vimocap.geometry.euler import euler_to_matrix
from vimocap.geometry.quaternions import matrix_to_quat, quat_to_matrix
from vimocap.stats import sample_rotation_noise

logger = logging.getLogger(__name__)

__all__ = [
    "ROLES",
    "ImuPlacement",
    "SensorSpec",
    "PlacementConfig",
    "DEFAULT_SENSOR_SPECS",
    "place_sensor",
    "place_sensors",
    "default_placement",
    "check_placements",
    "surface_distance",
    "placements_to_dict",
    "placements_from_dict",
]

#: Sensor roles: used by the tracker, or held out for evaluation (docs/design.md §6).
ROLES: tuple[str, ...] = ("tracking", "validation")

# R_BS closer to a rotation than this is re-orthonormalised (hand-written files carry rounded
# decimals); further off is an error.
_ROTATION_TOL = 1e-6


_NAME_PUNCT = str.maketrans({"_": "a", "-": "a", ".": "a"})


def _check_name(value, field_name: str) -> str:
    if not isinstance(value, str) or not value or not value.translate(_NAME_PUNCT).isalnum():
        raise ValueError(f"{field_name}: expected a non-empty name of letters, digits, '_', '-' or '.', got {value!r}")
    return value


def _float_array(value, shape: tuple[int, ...], field_name: str) -> np.ndarray:
    return check_exact_shape(value, shape, field_name)


def _rotation(value, field_name: str) -> np.ndarray:
    """A (3, 3) rotation: within 1e-6 of one it is projected onto SO(3), else ValueError."""
    R = _float_array(value, (3, 3), field_name)
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if err > _ROTATION_TOL or abs(det - 1.0) > _ROTATION_TOL:
        raise ValueError(
            f"{field_name}: expected a rotation matrix (R^T R = I and det R = +1 within {_ROTATION_TOL:g}), "
            f"got {R.tolist()} (max |R^T R - I| = {err:.3g}, det = {det:.6g})"
        )
    if err > 1e-15:
        U, _, Vt = np.linalg.svd(R)
        R = U @ Vt
    return R


@dataclass(frozen=True, eq=False)
class ImuPlacement:
    """One sensor rigidly attached to one body segment.

    name: sensor name (unique within a set of placements), e.g. ``"r_shank"``.
    segment: name of the body segment it is strapped to.
    R_BS: (3, 3) read-only rotation from the sensor frame to the segment frame (columns: the
        sensor's x, y, z axes in ``B``). Validated: within 1e-6 of a rotation it is projected onto
        SO(3), otherwise ValueError.
    position_B: (3,) read-only position of the sensor origin in the segment frame ``B``, metres
        (on the skin surface for :func:`default_placement`). Only the accelerometer depends on it.
    role: ``"tracking"`` (used by the tracker) or ``"validation"`` (held out for evaluation).

    Convention: ``R_WI @ R_IS = R_WB @ R_BS`` and ``p_W = p_WB + R_WB @ position_B``.
    Equality compares all fields exactly; instances are hashable.
    """

    name: str
    segment: str
    R_BS: np.ndarray
    position_B: np.ndarray
    role: str = "tracking"

    def __post_init__(self) -> None:
        _check_name(self.name, "name")
        _check_name(self.segment, "segment")
        object.__setattr__(self, "R_BS", _readonly(_rotation(self.R_BS, "R_BS")))
        object.__setattr__(self, "position_B", _readonly(_float_array(self.position_B, (3,), "position_B")))
        check_choice(self.role, "role", ROLES)

    def __eq__(self, other) -> bool:
        if not isinstance(other, ImuPlacement):
            return NotImplemented
        return (self.name == other.name and self.segment == other.segment and self.role == other.role
                and np.array_equal(self.R_BS, other.R_BS) and np.array_equal(self.position_B, other.position_B))

    def __hash__(self) -> int:
        return hash((self.name, self.segment, self.role, self.R_BS.tobytes(), self.position_B.tobytes()))

    @property
    def q_BS_wxyz(self) -> np.ndarray:
        """``R_BS`` as a unit quaternion (w, x, y, z), canonical sign (w >= 0)."""
        return matrix_to_quat(self.R_BS)


# ----------------------------------------------------------------------------- construction
@dataclass(frozen=True)
class SensorSpec:
    """Where and how to strap one sensor on a segment, relative to the segment's capsule.

    name, segment, role: as in :class:`ImuPlacement`.
    outward_B: (3,) direction (segment frame) from the capsule axis towards the skin spot; its
        component along the capsule axis is dropped (for a sphere it is used as is). The sensor's
        ``z_S`` is the outward skin normal there, before ``mounting_rad``.
    x_hint_B: (3,) direction (segment frame) the housing's long side ``x_S`` points to; projected
        onto the skin's tangent plane.
    along: position along the capsule axis, 0 at its ``p0``, 1 at its ``p1`` (ignored for spheres).
    capsule: which of the segment's capsules (index).
    mounting_rad: (3,) extra mounting rotation, intrinsic x-y-z Euler angles about the sensor's own
        axes, radians: ``R_BS = [x_S y_S z_S] @ euler_to_matrix(mounting_rad, "xyz")``.
    """

    name: str
    segment: str
    role: str = "tracking"
    outward_B: tuple[float, float, float] = (1.0, 0.0, 0.0)
    x_hint_B: tuple[float, float, float] = (0.0, 0.0, 1.0)
    along: float = 0.5
    capsule: int = 0
    mounting_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check_name(self.name, "name")
        _check_name(self.segment, "segment")
        check_choice(self.role, "role", ROLES)
        for f in ("outward_B", "x_hint_B", "mounting_rad"):
            arr = _float_array(getattr(self, f), (3,), f)
            if f != "mounting_rad" and np.linalg.norm(arr) < 1e-9:
                raise ValueError(f"{f}: expected a non-zero direction, got {arr.tolist()}")
            object.__setattr__(self, f, tuple(float(v) for v in arr))
        a = float(self.along) if isinstance(self.along, (int, float, np.number)) else math.nan
        if not (0.0 <= a <= 1.0):
            raise ValueError(f"along: expected a fraction in [0, 1] of the capsule axis, got {self.along!r}")
        object.__setattr__(self, "along", a)
        check_int(self.capsule, "capsule", 0)


def _deg3(a: float, b: float, c: float) -> tuple[float, float, float]:
    return (math.radians(a), math.radians(b), math.radians(c))


#: The paper's ten sensors on :func:`vimocap.body.default_humanoid` (faces +x, y to its left, z up;
#: right side at y < 0). Tracking: sacrum, lateral shanks (upper third), back of the forearms just
#: above the wrist (arms hanging, palms to the thighs: the back of the wrist faces outwards).
#: Validation: sternum, lateral upper arms, lateral thighs (middle). A few degrees of arbitrary
#: strap misalignment on every sensor.
DEFAULT_SENSOR_SPECS: tuple[SensorSpec, ...] = (
    SensorSpec("pelvis", "pelvis", "tracking", (-1.0, 0.0, -0.35), (0.0, 0.0, 1.0), 0.5, 0, _deg3(2.0, -3.0, 4.0)),
    SensorSpec("r_shank", "r_shank", "tracking", (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), 0.3, 0, _deg3(3.0, -2.0, 5.0)),
    SensorSpec("l_shank", "l_shank", "tracking", (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), 0.3, 0, _deg3(-2.0, 4.0, -3.0)),
    SensorSpec("r_forearm", "r_forearm", "tracking", (0.0, -1.0, 0.0), (0.0, 0.0, -1.0), 0.9, 0,
               _deg3(3.0, 4.0, -2.0)),
    SensorSpec("l_forearm", "l_forearm", "tracking", (0.0, 1.0, 0.0), (0.0, 0.0, -1.0), 0.9, 0,
               _deg3(-4.0, -2.0, 3.0)),
    SensorSpec("chest", "chest", "validation", (1.0, 0.0, -0.2), (0.0, 0.0, 1.0), 0.5, 0, _deg3(-3.0, 2.0, -4.0)),
    SensorSpec("r_upper_arm", "r_upper_arm", "validation", (0.0, -1.0, 0.0), (0.0, 0.0, -1.0), 0.5, 0,
               _deg3(4.0, -3.0, 2.0)),
    SensorSpec("l_upper_arm", "l_upper_arm", "validation", (0.0, 1.0, 0.0), (0.0, 0.0, -1.0), 0.5, 0,
               _deg3(-2.0, 3.0, 5.0)),
    SensorSpec("r_thigh", "r_thigh", "validation", (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), 0.5, 0, _deg3(2.0, 3.0, -3.0)),
    SensorSpec("l_thigh", "l_thigh", "validation", (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), 0.5, 0, _deg3(-3.0, 1.0, 2.0)),
)


@dataclass(frozen=True)
class PlacementConfig:
    """Options of :func:`default_placement`.

    sensors: the sensor specifications (default :data:`DEFAULT_SENSOR_SPECS`, the paper's ten).
    mounting_jitter_rad: RMS angle (radians) of an extra random mounting rotation per sensor,
        drawn from a von Mises-Fisher distribution on S^3 with the ``rng`` given to
        :func:`default_placement` (0: deterministic placement). Simulates a subject whose
        ``R_BS`` is not known in advance.
    """

    sensors: tuple[SensorSpec, ...] = DEFAULT_SENSOR_SPECS
    mounting_jitter_rad: float = 0.0

    def __post_init__(self) -> None:
        specs = tuple(self.sensors)
        if not specs:
            raise ValueError("sensors: expected at least one SensorSpec, got none")
        for i, s in enumerate(specs):
            if not isinstance(s, SensorSpec):
                raise ValueError(f"sensors[{i}]: expected a SensorSpec, got {type(s).__name__}")
        check_unique_names([s.name for s in specs], "sensors")
        object.__setattr__(self, "sensors", specs)
        j = self.mounting_jitter_rad
        jf = float(j) if isinstance(j, (int, float, np.number)) and not isinstance(j, bool) else math.nan
        if not (0.0 <= jf <= math.pi):
            raise ValueError(f"mounting_jitter_rad: expected an RMS angle in [0, pi] radians, got {j!r}")
        object.__setattr__(self, "mounting_jitter_rad", jf)


def _unit(v: np.ndarray, what: str, tol: float = 1e-3) -> np.ndarray:
    # directions are normalised inputs: a remaining component below tol (~0.06 deg) is degenerate
    n = float(np.linalg.norm(v))
    if n < tol:
        raise ValueError(what)
    return v / n


def place_sensor(model: BodyModel, spec: SensorSpec) -> ImuPlacement:
    """The :class:`ImuPlacement` of one :class:`SensorSpec` on ``model``: the sensor origin on the
    capsule surface, ``z_S`` along the outward skin normal, ``x_S`` along the projected
    ``x_hint_B``, then the extra ``mounting_rad`` rotation.

    Raises ValueError when the segment is unknown, has no such capsule, or the directions are
    degenerate (``outward_B`` along the capsule axis, ``x_hint_B`` along the skin normal).
    """
    if not isinstance(model, BodyModel):
        raise ValueError(f"model: expected a BodyModel, got {type(model).__name__}")
    if not isinstance(spec, SensorSpec):
        raise ValueError(f"spec: expected a SensorSpec, got {type(spec).__name__}")
    k = model.segment_index(spec.segment)
    caps = model.segments[k].capsules
    if spec.capsule >= len(caps):
        raise ValueError(f"spec {spec.name!r}.capsule: segment {spec.segment!r} has {len(caps)} capsule(s), "
                         f"got index {spec.capsule} (the sensor is placed on a capsule's surface)")
    cap = caps[spec.capsule]
    out = np.asarray(spec.outward_B)
    out = out / np.linalg.norm(out)
    axis = cap.p1 - cap.p0
    length = float(np.linalg.norm(axis))
    if length > 1e-12:
        e = axis / length
        centre = cap.p0 + spec.along * axis
        n = _unit(out - (out @ e) * e, f"spec {spec.name!r}.outward_B: {list(spec.outward_B)} is along the capsule "
                                      f"axis {e.tolist()}; expected a direction with a component across it")
    else:
        centre = cap.p0
        n = _unit(out, f"spec {spec.name!r}.outward_B: zero direction")
    position = centre + cap.radius * n
    hint = np.asarray(spec.x_hint_B)
    hint = hint / np.linalg.norm(hint)
    x = _unit(hint - (hint @ n) * n, f"spec {spec.name!r}.x_hint_B: {list(spec.x_hint_B)} is along the skin normal "
                                     f"{n.tolist()}; expected a direction with a tangential component")
    y = np.cross(n, x)
    R_base = np.stack([x, y, n], axis=1)
    R_BS = R_base @ euler_to_matrix(np.asarray(spec.mounting_rad), "xyz")
    return ImuPlacement(spec.name, spec.segment, R_BS, position, spec.role)


def place_sensors(model: BodyModel, specs: Iterable[SensorSpec], *, mounting_jitter_rad: float = 0.0,
                  rng=None) -> tuple[ImuPlacement, ...]:
    """:func:`place_sensor` for each spec, optionally with a random extra mounting rotation of RMS
    angle ``mounting_jitter_rad`` (vMF on S^3, applied in the sensor frame:
    ``R_BS <- R_BS @ E``) drawn from ``rng`` (Generator or seed) in spec order."""
    cfg = PlacementConfig(tuple(specs), mounting_jitter_rad)
    out = [place_sensor(model, s) for s in cfg.sensors]
    if cfg.mounting_jitter_rad > 0:
        gen = as_rng(rng)
        E = sample_rotation_noise(np.eye(3), cfg.mounting_jitter_rad, size=len(out), rng=gen)
        out = [ImuPlacement(p.name, p.segment, p.R_BS @ E[i], p.position_B, p.role) for i, p in enumerate(out)]
    return tuple(out)


def default_placement(model: BodyModel, config: PlacementConfig | None = None, *, rng=None) -> tuple[ImuPlacement, ...]:
    """The paper's ten sensors on ``model`` (see :data:`DEFAULT_SENSOR_SPECS`): five tracking
    (pelvis/sacrum, both shanks, both forearms near the wrist) then five validation
    (chest/sternum, both upper arms, both thighs).

    Positions follow the model's capsules, so a scaled model (``scale_to_height``) gets scaled
    positions. ``config.mounting_jitter_rad > 0`` adds a random mounting rotation per sensor
    from ``rng``. The segment names must exist in ``model`` (ValueError otherwise).
    """
    cfg = PlacementConfig() if config is None else config
    if not isinstance(cfg, PlacementConfig):
        raise ValueError(f"config: expected a PlacementConfig, got {type(cfg).__name__}")
    return place_sensors(model, cfg.sensors, mounting_jitter_rad=cfg.mounting_jitter_rad, rng=rng)


def check_placements(model: BodyModel | None, placements) -> tuple[ImuPlacement, ...]:
    """Validate a sequence of placements: ImuPlacement instances with unique names and, when a
    ``model`` is given, segments of that model. Returns them as a tuple."""
    if isinstance(placements, ImuPlacement):
        placements = (placements,)
    if isinstance(placements, (str, bytes, Mapping)) or not isinstance(placements, Iterable):
        raise ValueError(f"placements: expected a sequence of ImuPlacement, got {type(placements).__name__}")
    out = tuple(placements)
    if not out:
        raise ValueError("placements: expected at least one ImuPlacement, got none")
    for i, p in enumerate(out):
        if not isinstance(p, ImuPlacement):
            raise ValueError(f"placements[{i}]: expected an ImuPlacement, got {type(p).__name__}")
    check_unique_names([p.name for p in out], "placements")
    if model is not None:
        if not isinstance(model, BodyModel):
            raise ValueError(f"model: expected a BodyModel, got {type(model).__name__}")
        for i, p in enumerate(out):
            if p.segment not in model.segment_names:
                raise ValueError(f"placements[{i}] ({p.name!r}).segment: unknown segment {p.segment!r} in model "
                                 f"{model.name!r}; known: {', '.join(model.segment_names)}")
    return out


def surface_distance(model: BodyModel, placement: ImuPlacement) -> float:
    """Signed distance (metres) of the sensor origin from the surface of its segment's capsules:
    negative inside, 0 on the skin, positive outside (nan for a segment without capsules)."""
    (p,) = check_placements(model, (placement,))
    caps = model.segments[model.segment_index(p.segment)].capsules
    if not caps:
        return math.nan
    d = []
    for c in caps:
        ax = c.p1 - c.p0
        L2 = float(ax @ ax)
        u = 0.0 if L2 == 0 else min(1.0, max(0.0, float((p.position_B - c.p0) @ ax) / L2))
        d.append(float(np.linalg.norm(p.position_B - (c.p0 + u * ax))) - c.radius)
    return min(d)


# ----------------------------------------------------------------------------- TOML dicts
_FIELDS = ("name", "segment", "role", "R_BS", "position_B", "q_BS_wxyz")


def placements_to_dict(placements: Sequence[ImuPlacement]) -> dict:
    """Plain-data form for TOML / JSON: ``{"sensors": [{"name", "segment", "role", "R_BS"
    (3 rows of 3 floats), "position_B" (3 floats, metres)}, ...]}``. Exact round trip through
    :func:`placements_from_dict` (floats are written in full precision by ``tomli_w``)."""
    ps = check_placements(None, placements)
    return {"sensors": [{"name": p.name, "segment": p.segment, "role": p.role,
                         "R_BS": [[float(v) for v in row] for row in p.R_BS],
                         "position_B": [float(v) for v in p.position_B]} for p in ps]}


def placements_from_dict(data: Mapping) -> tuple[ImuPlacement, ...]:
    """Inverse of :func:`placements_to_dict`. Each sensor table needs ``name``, ``segment``,
    ``position_B`` and exactly one of ``R_BS`` (3x3) or ``q_BS_wxyz`` (4 floats, scalar first,
    normalised here); ``role`` defaults to ``"tracking"``. ValueError names the offending field,
    e.g. ``sensors[2].R_BS``."""
    if not isinstance(data, Mapping):
        raise ValueError(f"data: expected a mapping with a 'sensors' list, got {type(data).__name__}")
    extra = sorted(set(data) - {"sensors"})
    if extra:
        raise ValueError(f"data: unknown keys {extra}; expected only 'sensors'")
    if "sensors" not in data:
        raise ValueError("sensors: missing; expected a list of sensor tables")
    items = data["sensors"]
    if isinstance(items, (str, bytes, Mapping)) or not isinstance(items, Sequence):
        raise ValueError(f"sensors: expected a list of sensor tables, got {type(items).__name__}")
    out = []
    for i, item in enumerate(items):
        where = f"sensors[{i}]"
        if not isinstance(item, Mapping):
            raise ValueError(f"{where}: expected a table, got {type(item).__name__}")
        unknown = sorted(set(item) - set(_FIELDS))
        if unknown:
            raise ValueError(f"{where}: unknown fields {unknown}; expected {list(_FIELDS)}")
        for f in ("name", "segment", "position_B"):
            if f not in item:
                raise ValueError(f"{where}.{f}: missing")
        has_R, has_q = "R_BS" in item, "q_BS_wxyz" in item
        if has_R == has_q:
            raise ValueError(f"{where}.R_BS: expected exactly one of R_BS or q_BS_wxyz, got "
                             f"{'both' if has_R else 'neither'}")
        if has_R:
            R, rfield = item["R_BS"], "R_BS"
        else:
            rfield = "q_BS_wxyz"
            q = _field(lambda v: _float_array(v, (4,), "q_BS_wxyz"), item["q_BS_wxyz"], f"{where}.q_BS_wxyz")
            if np.linalg.norm(q) < 1e-9:
                raise ValueError(f"{where}.q_BS_wxyz: expected a non-zero quaternion, got {q.tolist()}")
            R = quat_to_matrix(q / np.linalg.norm(q))
        kwargs = dict(name=item["name"], segment=item["segment"], R_BS=R, position_B=item["position_B"],
                      role=item.get("role", "tracking"))
        try:
            out.append(ImuPlacement(**kwargs))
        except ValueError as exc:
            msg = str(exc)
            field_name = msg.split(":", 1)[0]
            if field_name == "R_BS":
                msg = rfield + msg[len("R_BS"):]
            raise ValueError(f"{where}.{msg}") from None
        if any(p.name == out[-1].name for p in out[:-1]):
            raise ValueError(f"{where}.name: duplicate sensor name {out[-1].name!r}")
    return check_placements(None, out)


def _field(fn, value, where: str):
    try:
        return fn(value)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(f"{where}:{msg.split(':', 1)[1] if ':' in msg else ' ' + msg}") from None
