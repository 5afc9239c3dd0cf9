"""Interacting Simulated Annealing (Gall et al.) over a particle set.

Each layer ``l`` weights the particles by ``exp(-beta_l V)``, with ``beta_l`` chosen so that
the weights keep an effective sample size of ``survival_rate * N`` (Gall's survival-rate
schedule: the annealing sharpens as far as the particle spread allows, never blindly),
resamples them (systematic resampling), and diffuses them with a Gaussian whose covariance
follows the weighted particle spread, scaled down layer by layer. An optional
``project`` hook maps each diffused particle back onto a constraint set (the IMU pose
manifold in hybrid tracking) and may mark particles infeasible.

Coarse to fine: with a ``coarse_energy`` (a cheaper approximation of the energy, e.g. the body
drawn as a coarser mesh), the first ``coarse_layers`` evaluations weigh the particles by it and
the rest by ``energy``. Each layer's ``beta`` is chosen from its own energies' spread, so a
constant difference between the two energies does not matter; the last layer, whose energies give
the estimate, is always weighed by ``energy``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vimocap._validate import as_rng

log = logging.getLogger(__name__)

__all__ = ["AnnealingConfig", "AnnealingResult", "anneal", "beta_for_survival", "systematic_resample"]


@dataclass(frozen=True)
class AnnealingConfig:
    """particles x layers is the energy-evaluation budget per frame.

    survival_rate: target effective sample size / N after weighting (0 < a < 1).
    diffusion: factor on the weighted particle covariance for the diffusion step, multiplied
    by ``diffusion_decay`` each layer. min_std: floor on the diffusion std (in parameter units)
    so the set never collapses to one point.
    """

    particles: int = field(default=150, metadata={"doc": "particles per layer"})
    layers: int = field(default=6, metadata={"doc": "annealing layers per frame"})
    survival_rate: float = field(default=0.5, metadata={"doc": "target effective sample size / N after weighting"})
    diffusion: float = field(default=0.5, metadata={"doc": "factor on the weighted particle covariance of the diffusion"})
    diffusion_decay: float = field(default=0.8, metadata={"doc": "the diffusion factor's decay per layer"})
    min_std: float = field(default=1e-3, metadata={"doc": "floor on the diffusion's spread, parameter units"})
    coarse_layers: int = field(default=0, metadata={"doc": "the first layers weighed by the coarser energy, where "
                                                           "there is one (the mesh's coarser surface); 0: none"})

    def __post_init__(self) -> None:
        if self.particles < 2:
            raise ValueError(f"particles: expected >= 2, got {self.particles}")
        if self.layers < 1:
            raise ValueError(f"layers: expected >= 1, got {self.layers}")
        if not 0.0 < self.survival_rate < 1.0:
            raise ValueError(f"survival_rate: expected in (0, 1), got {self.survival_rate}")
        if not 0 <= self.coarse_layers < self.layers:
            raise ValueError(f"coarse_layers: expected 0 <= coarse_layers < layers = {self.layers}, "
                             f"got {self.coarse_layers}")
        if self.diffusion < 0 or self.diffusion_decay <= 0 or self.min_std < 0:
            raise ValueError("diffusion, diffusion_decay, min_std: expected diffusion >= 0, decay > 0, min_std >= 0")


@dataclass(frozen=True)
class AnnealingResult:
    """particles (N, d) and their weights (N,) after the last layer; energies (N,) of those particles;
    estimate (d,) the weighted mean; best (d,) the lowest-energy particle; betas (layers,)."""

    particles: np.ndarray
    weights: np.ndarray
    energies: np.ndarray
    estimate: np.ndarray
    best: np.ndarray
    betas: np.ndarray


def _ess(w: np.ndarray) -> float:
    return 1.0 / float(np.sum(w * w))


def _weights(V: np.ndarray, beta: float) -> np.ndarray:
    finite = np.isfinite(V)
    lw = np.where(finite, -beta * (V - np.min(V[finite])), -np.inf)
    w = np.exp(lw)
    return w / w.sum()


def _ess_of_betas(dV: np.ndarray, log_betas: np.ndarray) -> np.ndarray:
    """ESS (B,) of the weights exp(-beta dV) for each beta = 10**log_betas; dV (N,) >= 0, inf allowed."""
    lw = -(10.0 ** log_betas)[:, None] * dV[None, :]
    w = np.exp(lw)
    s1 = w.sum(axis=1)
    return s1 * s1 / np.maximum((w * w).sum(axis=1), 1e-300)


def beta_for_survival(V, survival_rate: float, beta_max: float = 1e8) -> float:
    """The ``beta`` at which ``exp(-beta V)`` weights have ESS = survival_rate * N.

    The ESS falls monotonically with beta; the largest beta on a log grid whose ESS still reaches
    the target, refined on two more grids inside its bracket (three vectorised passes: 0.02% in beta).
    Infinite energies (infeasible particles) get zero weight. With all energies equal any
    beta works and ``beta_max`` is returned.
    """
    V = np.asarray(V, dtype=np.float64)
    finite = np.isfinite(V)
    if not finite.any():
        raise ValueError("V: every particle has an infinite energy (all infeasible)")
    target = survival_rate * V.size
    dV = np.where(finite, V - np.min(V[finite]), np.inf)
    lo, hi = -12.0, float(np.log10(beta_max))
    for _ in range(3):
        grid = np.linspace(lo, hi, 65)
        ok = _ess_of_betas(dV, grid) >= target * (1.0 - 1e-12)
        if ok[-1]:
            return 10.0 ** grid[-1]
        if not ok[0]:
            return 10.0 ** grid[0]
        k = int(np.flatnonzero(ok)[-1])  # ESS is monotone: the last grid beta that keeps the target
        lo, hi = grid[k], grid[k + 1]
    return 10.0 ** lo


def systematic_resample(w: np.ndarray, rng) -> np.ndarray:
    """Indices (N,) drawn by systematic resampling of normalised weights (low variance)."""
    rng = as_rng(rng)
    n = w.size
    positions = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(np.cumsum(w), positions), n - 1)


def anneal(
    energy: Callable[[np.ndarray], np.ndarray],
    particles: np.ndarray,
    config: AnnealingConfig,
    rng=None,
    *,
    project: Callable[[np.ndarray, np.random.Generator], tuple[np.ndarray, np.ndarray]] | None = None,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    active: np.ndarray | None = None,
    coarse_energy: Callable[[np.ndarray], np.ndarray] | None = None,
) -> AnnealingResult:
    """Minimise ``energy`` over particles (N, d) by interacting simulated annealing.

    energy: maps (N, d) particles to (N,) energies (inf for infeasible). project: optional
    ``(particles, rng) -> (particles, feasible)``, applied after every diffusion (and to the
    initial set); infeasible particles get infinite energy. lower/upper: (d,) box bounds the
    diffusion is reflected into (e.g. joint limits of the sampled parameters). active:
    indices of the dimensions that are diffused (default all); the others are left to
    ``project`` (the passive joints of hybrid tracking). coarse_energy: as ``energy``, cheaper;
    it weighs the first ``config.coarse_layers`` evaluations (the module docstring).
    """
    rng = as_rng(rng)
    x = np.array(particles, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] != config.particles:
        raise ValueError(f"particles: expected shape ({config.particles}, d), got {x.shape}")

    def evaluate(x, layer):
        feasible = np.ones(x.shape[0], dtype=bool)
        if project is not None:
            x, feasible = project(x, rng)
        f = coarse_energy if coarse_energy is not None and layer < config.coarse_layers else energy
        V = np.asarray(f(x), dtype=np.float64)
        if not feasible.any():
            # every particle off the constraint set (e.g. sensor orientations no joint reaches):
            # weigh them as they are rather than stop; the least-squares poses are the best there is
            log.debug("anneal: no feasible particle in this layer; using the energies of all")
            return x, V
        return x, np.where(feasible, V, np.inf)

    act = np.arange(x.shape[1]) if active is None else np.asarray(active, dtype=np.int64)
    x, V = evaluate(x, 0)
    betas = []
    scale = config.diffusion
    for layer in range(config.layers):
        beta = beta_for_survival(V, config.survival_rate)
        betas.append(beta)
        w = _weights(V, beta)
        if layer == config.layers - 1:
            break
        xa = x[:, act]
        mean = w @ xa
        cov = ((xa - mean) * w[:, None]).T @ (xa - mean)
        idx = systematic_resample(w, rng)
        x = x[idx].copy()
        cov = scale * cov + (config.min_std**2) * np.eye(act.size)
        x[:, act] += rng.multivariate_normal(np.zeros(act.size), cov, size=x.shape[0], method="cholesky")
        if lower is not None or upper is not None:
            x = _reflect(x, lower, upper)
        x, V = evaluate(x, layer + 1)
        scale *= config.diffusion_decay
    w = _weights(V, betas[-1])
    best = x[int(np.argmin(V))]
    return AnnealingResult(x, w, V, w @ x, best, np.array(betas))


def _reflect(x, lower, upper):
    lo = -np.inf if lower is None else lower
    hi = np.inf if upper is None else upper
    x = np.where(x < lo, 2 * lo - x, x)
    x = np.where(x > hi, 2 * hi - x, x)
    return np.clip(x, lo, hi)
