"""The tracker's energy as a list of weighted terms (docs/design.md §6.3).

A term is a class with a ``name``, the configuration it reads and a ``__call__`` that maps an
:class:`EnergyContext` (the poses of one energy call, their forward kinematics, the frame's
observation) to (P,) energies before its weight; the tracker sums ``weight * term(ctx)`` over the
terms that apply, in order. The built-in terms own a branch of
:class:`~vimocap.tracking.config.TrackerConfig` (``config_attr``); a new term is one class
registered with :func:`register_term` and one entry of ``TrackerConfig.terms`` (its name and its
settings, read into the class's ``Config``), nothing else (docs/design.md §6.3 has the example).

Convention: every pose is (D,) in the model's DoF order (metres, radians); terms that vanish for a
frame (no keypoints, no reference pose yet) say so in :meth:`EnergyTerm.applies` rather than
returning zeros, so that a frame's energy is the same sum of floating-point numbers as before.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from vimocap.tracking.twist_moves import twist_from_quaternions, twist_steps, wrap_angle
from vimocap.vision.camera import project_to_cameras
from vimocap.body.surface import body_surface
from vimocap.vision.energy import FrameObservation, image_energy, image_energy_moving, keypoint_energy, moving_base
from vimocap.vision.mesh_render import triangle_flags
from vimocap.vision.skinned_energy import skinned_mesh_energy, skinned_mesh_energy_moving, skinned_mesh_moving_base
from vimocap.vision.render import project_capsules

__all__ = ["EnergyContext", "EnergyTerm", "ImageTerm", "KeypointTerm", "PosePriorTerm", "MotionPriorTerm",
           "TwistMotionTerm", "BUILTIN_TERMS", "register_term", "unregister_term", "registered_terms", "build_terms", "weighted_sum", "term_config"]


@dataclass
class EnergyContext:
    """One energy call: ``poses`` (P, D); ``obs`` the frame's observation; ``fk`` their forward
    kinematics ((P, S, 3, 3), (P, S, 3)); ``moving`` (S,) segment flags and ``base`` the render
    of the rest of the body where the poses differ only in those segments (a limb's refinement;
    :meth:`ImageTerm.moving_base`); ``coarse``: the image term draws the body's coarser surface
    where it has one (the first annealing layers, ``AnnealingConfig.coarse_layers``)."""

    tracker: Any
    obs: FrameObservation | None  # None only for a term that reads no images (Tracker.term_energy)
    poses: np.ndarray
    fk: tuple
    moving: np.ndarray | None = None
    base: Any = None  # the image term's MovingBase or MeshMovingBase
    coarse: bool = False
    _quats: np.ndarray | None = field(default=None, repr=False)

    @property
    def quats(self) -> np.ndarray:
        """(P, n, 4) rotations (w, x, y, z) of the sampled ball joints, computed once per call
        for every term that reads them."""
        if self._quats is None:
            self._quats = self.tracker.joint_quats(self.poses)
        return self._quats


class EnergyTerm:
    """A weighted term of the tracker's energy. Subclasses set ``name``, either ``config_attr``
    (the branch of TrackerConfig they own) or ``Config`` (a frozen dataclass with a ``weight``
    field, read from ``TrackerConfig.terms[name]``), and implement ``__call__``. ``motion_prior``:
    the term measures steps from the frame's reference pose, so the first frame's search (which
    has none) leaves it out (:meth:`~vimocap.tracking.tracker.Tracker.without_motion_prior`)."""

    name: ClassVar[str]
    config_attr: ClassVar[str | None] = None
    Config: ClassVar[type | None] = None
    motion_prior: ClassVar[bool] = False

    def __init__(self, tracker, config) -> None:
        self.config = config
        self.weight = float(getattr(config, "weight", 1.0))

    def applies(self, ctx: EnergyContext) -> bool:
        """Whether the term is part of this call's energy (default: a positive weight)."""
        return self.weight > 0

    def set_reference(self, tracker, centre: np.ndarray, quats: np.ndarray | None) -> None:
        """The frame's reference pose (D,) (the last estimate or the keypoint prediction) and its
        sampled ball joints' quaternions (or None where none are sampled)."""

    def __call__(self, ctx: EnergyContext) -> np.ndarray:
        raise NotImplementedError


class ImageTerm(EnergyTerm):
    """Silhouette and chamfer against the frame's masks and edges (their weights inside the
    kernel, ``TrackerConfig.energy``) of the body drawn as ``TrackerConfig.shape``: its capsules
    (:func:`vimocap.vision.energy.image_energy`) or its skinned surface
    (:func:`vimocap.vision.mesh_energy.mesh_image_energy`, the mesh of the model's
    ``surface_shape``, :func:`vimocap.body.surface.body_surface`)."""

    name = "image"
    config_attr = "energy"

    def __init__(self, tracker, config) -> None:
        super().__init__(tracker, config)
        self.weight = 1.0
        model = tracker.model
        self.shape = tracker.config.shape
        self.surface = body_surface(model) if self.shape == "mesh" else None
        self._cap_seg = model.capsule_arrays()[0] if self.shape == "capsules" else None
        self._triangle_flags: dict = {}  # moving segment flags -> moving triangle flags

    def _flags(self, moving: np.ndarray) -> np.ndarray:
        """The drawn primitives (capsules or triangles) that the (S,) moving segments move."""
        if self.surface is None:
            return moving[self._cap_seg]
        key = np.asarray(moving, dtype=bool).tobytes()
        if key not in self._triangle_flags:
            self._triangle_flags[key] = triangle_flags(self.surface.vertex_flags(moving), self.surface.triangles)
        return self._triangle_flags[key]

    def _project(self, ctx: EnergyContext):
        t = ctx.tracker
        return project_capsules(t.model, t.cameras, fk=ctx.fk)

    def moving_base(self, ctx: EnergyContext, moving: np.ndarray):
        """The body of ``ctx.poses[0]`` outside the (S,) ``moving`` segments, drawn once against
        ``ctx.obs`` (the ``base`` of the calls whose poses differ only in those segments)."""
        assert ctx.obs is not None
        if self.surface is None:
            return moving_base(self._project(ctx), ctx.obs, self._flags(moving), self.config)
        return skinned_mesh_moving_base(self.surface, ctx.fk, ctx.tracker.cameras, ctx.obs, self._flags(moving),
                                        self.config)

    def __call__(self, ctx: EnergyContext) -> np.ndarray:
        if ctx.obs is None:
            raise ValueError("the image term needs the frame's observation")
        if self.surface is None:
            proj = self._project(ctx)
            if ctx.moving is None:
                return image_energy(proj, ctx.obs, self.config)
            return image_energy_moving(proj, ctx.obs, self._flags(ctx.moving), self.config, base=ctx.base)
        cams = ctx.tracker.cameras
        if ctx.moving is None:
            surface = self.surface.coarser if ctx.coarse and self.surface.coarser is not None else self.surface
            return skinned_mesh_energy(surface, ctx.fk, cams, ctx.obs, self.config)
        flags = self._flags(ctx.moving)
        base = ctx.base
        if base is None:  # a limb's particles without a base drawn for them: draw it from the first
            base = skinned_mesh_moving_base(self.surface, ctx.fk, cams, ctx.obs, flags, self.config)
        return skinned_mesh_energy_moving(self.surface, ctx.fk, cams, ctx.obs, flags, base, self.config)


class KeypointTerm(EnergyTerm):
    """The 2D keypoints: model points projected into every camera, compared robustly
    (:func:`vimocap.vision.energy.keypoint_energy`); weight ``energy.keypoints``."""

    name = "keypoints"
    config_attr = "energy"

    def __init__(self, tracker, config) -> None:
        super().__init__(tracker, config)
        self.weight = float(config.keypoints)
        model = tracker.model
        self.mapping = tracker.keypoint_mapping
        self.site_seg = np.array([model.segment_index(st.segment) for st in model.sites], dtype=np.int64)
        self.site_pos = np.array([st.position for st in model.sites]).reshape(-1, 3)

    def applies(self, ctx: EnergyContext) -> bool:
        return self.weight > 0 and ctx.obs is not None and ctx.obs.keypoints is not None and self.mapping is not None

    def __call__(self, ctx: EnergyContext) -> np.ndarray:
        assert ctx.obs is not None and ctx.obs.keypoints is not None and self.mapping is not None  # applies()
        keypoints, mapping = ctx.obs.keypoints, self.mapping
        if keypoints.shape[1] != len(mapping):
            raise ValueError(f"obs.keypoints: {keypoints.shape[1]} keypoints per camera but the keypoint mapping has "
                             f"{len(mapping)} ({mapping.names})")
        R, p = ctx.fk
        sites = p[:, self.site_seg] + np.einsum("pkij,kj->pki", R[:, self.site_seg], self.site_pos)
        pts = mapping.model_points(np.concatenate([p, sites], axis=1))  # (P, J, 3)
        uv = project_to_cameras(ctx.tracker.cameras, pts)  # (P, C, J, 2)
        return keypoint_energy(uv, keypoints, self.config.keypoint_tau)


class PosePriorTerm(EnergyTerm):
    """The pose prior (``TrackerConfig.pose_prior``): ``mean_j (wrap(tau_j - c_j) / std)^2`` over
    the sampled ball joints' twists about their bones (``dofs = "twist"``), or ``mean_d (x_d /
    std)^2`` over the held joint angles (``"twist_euler"``, ``"all"``)."""

    name = "pose_prior"
    config_attr = "pose_prior"

    def __init__(self, tracker, config) -> None:
        super().__init__(tracker, config)
        from vimocap.tracking.tracker import twist_dofs

        model = tracker.model
        self.twists: list = []
        self.held = np.zeros(0, dtype=np.int64)
        if config.dofs == "twist":
            centres = {k: float(np.deg2rad(v)) for k, v in config.centres_deg.items()}
            self.twists = [(tj, float(centres.get(tj.name, 0.0))) for tj in tracker.sampled_twists]
            self.centres = np.array([c for _, c in self.twists])
            self.bones = tracker.twist_pack[2]
        else:
            root = set(model.joints[0].dofs.tolist())
            held = set(twist_dofs(model).tolist()) if config.dofs == "twist_euler" else set(range(model.n_dofs))
            self.held = np.array([d for d in tracker.active if model.dof_is_rotation[d] and d not in root
                                  and d in held], dtype=np.int64)

    def applies(self, ctx: EnergyContext) -> bool:
        return self.weight > 0 and bool(self.held.size or self.twists)

    def __call__(self, ctx: EnergyContext) -> np.ndarray:
        if self.twists:
            z = wrap_angle(twist_from_quaternions(ctx.quats, self.bones) - self.centres)
        else:
            z = ctx.poses[:, self.held]
        z = z / self.config.std
        return np.mean(z * z, axis=1)


class MotionPriorTerm(EnergyTerm):
    """The motion prior as a term (``motion.weight``): ``mean_d ((x_d - x_ref,d) / std_d)^2``
    over the sampled DoFs, the per-DoF spreads of the random walk."""

    name = "motion"
    config_attr = "motion"
    motion_prior = True

    def __init__(self, tracker, config) -> None:
        super().__init__(tracker, config)
        self.active = tracker.active
        self.std = tracker.prior_std[tracker.active]
        self.reference: np.ndarray | None = None

    def set_reference(self, tracker, centre, quats) -> None:
        self.reference = centre

    def applies(self, ctx: EnergyContext) -> bool:
        return self.weight > 0 and self.reference is not None

    def __call__(self, ctx: EnergyContext) -> np.ndarray:
        assert self.reference is not None  # applies() holds it
        z = (ctx.poses[:, self.active] - self.reference[self.active]) / self.std
        return np.mean(z * z, axis=1)


class TwistMotionTerm(EnergyTerm):
    """The twist motion prior (``TrackerConfig.twist_motion``): ``mean_j g_j rho(d_j / s_j)``,
    ``d_j`` joint j's turn about its bone since the reference pose, ``rho(z) = c^2 z^2 / (c^2 +
    z^2)`` (``cap`` c), ``g_j = max(cos(hinge), 0)^2`` of the hinge below it in the reference pose."""

    name = "twist_motion"
    config_attr = "twist_motion"
    motion_prior = True

    def __init__(self, tracker, config) -> None:
        super().__init__(tracker, config)
        model = tracker.model
        sampled = tracker.sampled_twists
        steps = {k: float(np.deg2rad(v)) for k, v in config.std_deg.items()}
        self.index = np.array([k for k, tj in enumerate(sampled) if tj.name in steps], dtype=np.int64)
        self.names = [sampled[k].name for k in self.index]
        self.std = np.array([steps[n] for n in self.names])
        self.bones = tracker.twist_pack[2][self.index] if self.index.size else np.zeros((0, 3))
        # the hinge hanging off each held joint (the elbow under the shoulder), -1 where none
        self.hinge = np.full(self.index.size, -1, dtype=np.int64)
        if config.hinge:
            for i, name in enumerate(self.names):
                seg = model.joint(name).segment
                hinges = [j.rotation_dofs[0] for j in model.joints
                          if j.parent_segment == seg and j.rotation_dofs.size == 1]
                if len(hinges) == 1:
                    self.hinge[i] = hinges[0]
        self.gain = np.ones(self.index.size)
        self.q_ref: np.ndarray | None = None

    def set_reference(self, tracker, centre, quats) -> None:
        self.q_ref = quats
        h = self.hinge
        self.gain = np.where(h >= 0, np.maximum(np.cos(centre[np.maximum(h, 0)]), 0.0) ** 2, 1.0)

    def applies(self, ctx: EnergyContext) -> bool:
        return self.weight > 0 and self.q_ref is not None and bool(self.index.size)

    def __call__(self, ctx: EnergyContext) -> np.ndarray:
        k = self.index
        assert self.q_ref is not None  # applies() holds it
        z = twist_steps(ctx.quats[:, k], self.q_ref[k], self.bones) / self.std
        z2 = z * z
        c2 = self.config.cap ** 2
        return np.mean(self.gain * (c2 * z2 / (c2 + z2)), axis=1)


#: The built-in terms, in the order their energies are summed.
BUILTIN_TERMS: tuple[type[EnergyTerm], ...] = (ImageTerm, KeypointTerm, PosePriorTerm, MotionPriorTerm,
                                               TwistMotionTerm)

_REGISTRY: dict[str, type[EnergyTerm]] = {}


def register_term(cls: type[EnergyTerm]) -> type[EnergyTerm]:
    """Class decorator: make ``cls`` available as ``TrackerConfig.terms[cls.name]``. Its ``Config``
    must be a frozen dataclass with a ``weight`` field (default 0: off until configured)."""
    if not (isinstance(cls, type) and issubclass(cls, EnergyTerm)):
        raise ValueError(f"register_term: expected an EnergyTerm subclass, got {cls!r}")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"{cls.__name__}.name: expected an identifier, got {name!r}")
    if name in {t.name for t in BUILTIN_TERMS} or _REGISTRY.get(name, cls) is not cls:
        raise ValueError(f"{cls.__name__}.name: {name!r} is taken by another energy term")
    cfg = getattr(cls, "Config", None)
    if not (dataclasses.is_dataclass(cfg) and "weight" in {f.name for f in dataclasses.fields(cfg)}):
        raise ValueError(f"{cls.__name__}.Config: expected a dataclass with a 'weight' field")
    _REGISTRY[name] = cls
    return cls


def unregister_term(name: str) -> None:
    """Forget the registered term ``name`` (KeyError if there is none)."""
    del _REGISTRY[name]


def registered_terms() -> dict[str, type[EnergyTerm]]:
    """The terms :func:`register_term` added, by name."""
    return dict(_REGISTRY)


def term_config(name: str, table) -> Any:
    """The ``Config`` of registered term ``name`` from its settings (a dict or the Config itself);
    ValueError naming ``terms.<name>`` for an unknown term or setting."""
    from vimocap.tracking.config import from_table

    cls = _REGISTRY.get(name)
    if cls is None:
        known = ", ".join(sorted(_REGISTRY)) or "none registered"
        raise ValueError(f"terms.{name}: unknown energy term (registered: {known})")
    config_cls = cls.Config
    assert config_cls is not None  # register_term checked it
    if isinstance(table, config_cls):
        return table
    return from_table(config_cls, table, where=f"terms.{name}")


def build_terms(tracker, config) -> list[EnergyTerm]:
    """The tracker's terms: the built-in ones from their branches of ``config``, then each entry
    of ``config.terms`` (registered terms) in its order."""
    out: list[EnergyTerm] = [cls(tracker, getattr(config, str(cls.config_attr))) for cls in BUILTIN_TERMS]
    for name, table in config.terms.items():
        out.append(_REGISTRY[name](tracker, term_config(name, table)))
    return out


def weighted_sum(terms, ctx: EnergyContext, *, motion_prior: bool = True) -> np.ndarray:
    """(P,) ``sum weight * term(ctx)`` over the ``terms`` that apply, in order (the motion-prior
    terms left out where ``motion_prior`` is False)."""
    total = None
    for term in terms:
        if (term.motion_prior and not motion_prior) or not term.applies(ctx):
            continue
        e = term.weight * term(ctx)
        total = e if total is None else total + e
    if total is None:
        raise ValueError("the tracker's energy has no term that applies: the image term should always")
    return total
