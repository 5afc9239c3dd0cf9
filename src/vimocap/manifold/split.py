"""The split of the pose vector into active and passive parameters (docs/design.md §4).

For each tracking sensor one 3-DoF group of rotational DoFs on the chain from the root
to the sensor's segment is passive: it is computed in closed form from the sensor's
orientation, so the optimiser samples only the active rest. By default the group is
the first 3-DoF joint met walking from the sensor's segment towards the root that is
not passive already (shank sensor: hip; foot sensor: ankle; pelvis sensor: root
orientation; forearm sensor: shoulder). An override may name another joint, or any three
rotational DoFs on the chain (e.g. two shoulder axes and the elbow, with the third
shoulder axis active): then the IK axes depend on the active angles between them and a
solution need not exist.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from vimocap._validate import readonly as _ro
from vimocap.body.model import BodyModel
from vimocap.geometry.rotations import is_rotation_matrix

__all__ = ["PassiveGroup", "ManifoldSplit", "split_for_sensors"]


@dataclass(frozen=True, eq=False)
class PassiveGroup:
    """Three passive rotational DoFs solved from one sensor.

    With ``E_i = exp(th_i hat(w_i))`` over zero-pose world axes and ``A``, ``B``, ``P``, ``Q``
    the products of exponentials over the DoFs ``between1``, ``between2``, ``before`` and
    ``after`` (all known when the group is solved)::

        R_WB_k = P E_1 A E_2 B E_3 Q R_WB_k(0)
               = P exp(th_1 w_1^) exp(th_2 (A w_2)^) exp(th_3 (A B w_3)^) A B Q R_WB_k(0)

    so ``three_axis_ik(w_1, A w_2, A B w_3, P^T R_WB_k R_WB_k(0)^T Q^T (A B)^T)`` gives the angles.
    ``standard`` groups (a whole 3-DoF joint: ``A = B = I``) with orthogonal axes always have
    an exact solution.
    """

    sensor: str
    sensor_index: int
    segment: int
    joint: str | None
    dofs: np.ndarray
    before: np.ndarray
    between1: np.ndarray
    between2: np.ndarray
    after: np.ndarray
    axes: np.ndarray
    rest_R_WB: np.ndarray
    R_BS: np.ndarray

    @property
    def standard(self) -> bool:
        return self.between1.size == 0 and self.between2.size == 0


@dataclass(frozen=True, eq=False)
class ManifoldSplit:
    """Active/passive split of a model's pose vector for a set of tracking sensors.

    groups: in solve order (root outwards). passive: (D,) bool mask. active_dofs: indices of
    the active DoFs (root translation included). sensor_names: the order in which
    :func:`vimocap.manifold.reconstruct` expects sensor orientations.
    """

    model: BodyModel
    groups: tuple[PassiveGroup, ...]
    passive: np.ndarray
    active_dofs: np.ndarray
    sensor_names: tuple[str, ...]

    @property
    def passive_dofs(self) -> np.ndarray:
        return np.flatnonzero(self.passive)

    def describe(self) -> list[str]:
        """One line per group: sensor, segment, passive DoF names."""
        m = self.model
        return [
            f"{g.sensor} ({m.segment_names[g.segment]}): passive {', '.join(m.dof_names[d] for d in g.dofs)}"
            for g in self.groups
        ]


def _sensor_fields(sensor, i: int):
    try:
        name, segment, R_BS = sensor.name, sensor.segment, sensor.R_BS
    except AttributeError:
        try:
            name, segment, R_BS = sensor
        except (TypeError, ValueError):
            raise ValueError(
                f"sensors[{i}]: expected an ImuPlacement (name, segment, R_BS) or a (name, segment, R_BS) tuple, "
                f"got {type(sensor).__name__}"
            ) from None
    R_BS = np.asarray(R_BS, dtype=np.float64)
    if R_BS.shape != (3, 3) or not bool(is_rotation_matrix(R_BS, tol=1e-6)):
        raise ValueError(f"sensors[{i}] ({name!r}): R_BS must be a 3x3 rotation matrix, got {R_BS.tolist()}")
    return str(name), segment, R_BS


def _group_dofs(model: BodyModel, chain: np.ndarray, spec, sensor: str, taken: set[int]) -> tuple[np.ndarray, str | None]:
    """Resolve an override: a joint name, or three DoF names / indices on the chain."""
    if isinstance(spec, str):
        try:
            j = model.joint(spec)
        except (KeyError, ValueError, IndexError):
            raise ValueError(f"passive[{sensor!r}]: unknown joint {spec!r}; joints: {', '.join(model.joint_names)}") from None
        if j.rotation_dofs.size != 3:
            raise ValueError(f"passive[{sensor!r}]: joint {spec!r} has {j.rotation_dofs.size} rotational DoFs, need 3")
        dofs, joint = np.asarray(j.rotation_dofs), j.name
    else:
        items = list(spec)
        if len(items) != 3:
            raise ValueError(f"passive[{sensor!r}]: expected a joint name or 3 DoFs, got {spec!r}")
        dofs = np.array([model.dof_index(d) if isinstance(d, str) else int(d) for d in items])
        joint = None
    pos = []
    for d in dofs:
        hit = np.flatnonzero(chain == d)
        if hit.size == 0:
            raise ValueError(
                f"passive[{sensor!r}]: DoF {model.dof_names[d]!r} is not a rotational DoF on the chain of the sensor's segment"
            )
        pos.append(int(hit[0]))
    if sorted(pos) != pos or len(set(pos)) != 3:
        raise ValueError(f"passive[{sensor!r}]: the 3 DoFs must be distinct and in chain order (root first)")
    clash = [model.dof_names[d] for d in dofs if int(d) in taken]
    if clash:
        raise ValueError(f"passive[{sensor!r}]: DoFs {clash} are already passive for another sensor")
    return dofs, joint


def split_for_sensors(
    model: BodyModel, sensors: Sequence, passive: Mapping[str, object] | None = None
) -> ManifoldSplit:
    """Choose the passive DoFs for the given tracking sensors.

    sensors: ImuPlacement-like objects (``name``, ``segment``, ``R_BS``) or
    ``(name, segment, R_BS)`` tuples. passive: optional overrides, sensor name -> joint name
    or three DoF names (chain order). Raises ValueError naming the sensor when no free
    3-DoF joint is left on its chain or an override is invalid.
    """
    if not isinstance(model, BodyModel):
        raise ValueError(f"model: expected a BodyModel, got {type(model).__name__}")
    fields = [_sensor_fields(s, i) for i, s in enumerate(sensors)]
    names = [f[0] for f in fields]
    if len(set(names)) != len(names):
        raise ValueError(f"sensors: names must be unique, got {names}")
    passive = dict(passive or {})
    unknown = set(passive) - set(names)
    if unknown:
        raise ValueError(f"passive: overrides name unknown sensors {sorted(unknown)}; sensors: {names}")
    segs = []
    for (name, segment, _), i in zip(fields, range(len(fields))):
        try:
            segs.append(model.segment_index(segment))
        except (KeyError, ValueError, IndexError):
            raise ValueError(
                f"sensors[{i}] ({name!r}): unknown segment {segment!r}; segments: {', '.join(model.segment_names)}"
            ) from None
    # root outwards: sensors nearer the root claim their joints first
    order = sorted(range(len(fields)), key=lambda i: (len(model.segment_chain(segs[i])), i))
    taken: set[int] = set()
    groups = []
    for i in order:
        name, _, R_BS = fields[i]
        k = segs[i]
        chain = np.asarray(model.chain_dofs(k, rotations_only=True))
        dofs: np.ndarray | None
        if name in passive:
            dofs, joint = _group_dofs(model, chain, passive[name], name, taken)
        else:
            dofs, joint = None, None
            for s in model.segment_chain(k)[::-1]:
                j = model.joints[s]
                if j.rotation_dofs.size == 3 and not any(int(d) in taken for d in j.rotation_dofs):
                    dofs, joint = np.asarray(j.rotation_dofs), j.name
                    break
            if dofs is None:
                raise ValueError(
                    f"sensor {name!r} on segment {model.segment_names[k]!r}: no free 3-DoF joint left on its chain "
                    "(each tracking sensor needs one; give an override or drop a sensor)"
                )
        pos = [int(np.flatnonzero(chain == d)[0]) for d in dofs]
        axes = np.stack([model.dof_axis[d] for d in dofs])
        for a, b, label in ((0, 1, "1-2"), (1, 2, "2-3")):
            if np.linalg.norm(np.cross(axes[a], axes[b])) < 1e-6:
                raise ValueError(f"passive[{name!r}]: axes {label} are parallel at the zero pose; IK needs them distinct")
        taken.update(int(d) for d in dofs)
        groups.append(
            PassiveGroup(
                sensor=name,
                sensor_index=i,
                segment=k,
                joint=joint,
                dofs=_ro(dofs, np.int64),
                before=_ro(chain[: pos[0]], np.int64),
                between1=_ro(chain[pos[0] + 1 : pos[1]], np.int64),
                between2=_ro(chain[pos[1] + 1 : pos[2]], np.int64),
                after=_ro(chain[pos[2] + 1 :], np.int64),
                axes=_ro(axes),
                rest_R_WB=_ro(model.rest_R_WB[k]),
                R_BS=_ro(R_BS),
            )
        )
    # every DoF a group's products read must be active or solved by an earlier group
    solved: set[int] = set()
    for g in groups:
        for d in np.concatenate([g.before, g.between1, g.between2, g.after]):
            if int(d) in taken and int(d) not in solved:
                raise ValueError(
                    f"passive[{g.sensor!r}]: its chain needs {model.dof_names[d]!r}, which is passive for a sensor "
                    "solved later; choose overrides that can be solved root outwards"
                )
        solved.update(int(d) for d in g.dofs)
    mask = np.zeros(model.n_dofs, dtype=bool)
    mask[list(taken)] = True
    return ManifoldSplit(
        model=model,
        groups=tuple(groups),
        passive=_ro(mask, bool),
        active_dofs=_ro(np.flatnonzero(~mask), np.int64),
        sensor_names=tuple(names),
    )
