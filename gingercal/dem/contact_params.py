"""Material and contact-pair parameter tables, as the dense arrays the contact kernels index by material id."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gingercal.errors import InputError
from gingercal.io.materials import Materials


@dataclass(frozen=True)
class SolidSpec:
    """One solid material: SI units (kg/m³, Pa)."""

    name: str
    density: float
    youngs_modulus: float
    poisson_ratio: float
    shear_modulus: float | None = None  # None: E / (2 (1 + nu))

    @property
    def G(self) -> float:
        return self.shear_modulus if self.shear_modulus is not None else self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class PairSpec:
    """Contact parameters of a material pair.

    Attributes
    ----------
    restitution : float
        Coefficient of restitution e, (0, 1].
    sliding_friction, rolling_friction : float
        Coefficients μ_s, μ_r, >= 0.
    cohesion : float
        Linear cohesion energy density k_c, Pa (= J/m³), >= 0: while two bodies overlap, an
        attraction k_c π R* δ (docs/contact-law.md). 0: none.
    """

    restitution: float
    sliding_friction: float
    rolling_friction: float
    cohesion: float = 0.0


def beta_of(e: float) -> float:
    """β = ln e / sqrt(ln² e + π²) (≤ 0; 0 for e = 1)."""
    if e >= 1.0:
        return 0.0
    le = math.log(e)
    return le / math.sqrt(le * le + math.pi * math.pi)


@dataclass(frozen=True)
class MaterialTable:
    """Solids by integer id and the contact parameters of each pair of ids.

    Attributes
    ----------
    solids : tuple of SolidSpec
        Index = material id used by spheres and walls.
    pairs : dict
        ``(a, b) -> PairSpec`` with a <= b; every pair the simulation meets must be present.
    """

    solids: tuple[SolidSpec, ...]
    pairs: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for i, s in enumerate(self.solids):
            for name, v in (("density", s.density), ("youngs_modulus", s.youngs_modulus), ("shear_modulus", s.G)):
                if not (math.isfinite(v) and v > 0):
                    raise InputError(f"material {i} ({s.name}): {name} must be finite and > 0, found {v}")
            if not (-1.0 < s.poisson_ratio < 0.5):
                raise InputError(f"material {i} ({s.name}): poisson_ratio must be in (-1, 0.5), found {s.poisson_ratio}")
        norm = {}
        for (a, b), p in self.pairs.items():
            key = (min(a, b), max(a, b))
            if not (0 < p.restitution <= 1):
                raise InputError(f"pair {key}: restitution must be in (0, 1], found {p.restitution}")
            if p.sliding_friction < 0 or p.rolling_friction < 0:
                raise InputError(f"pair {key}: friction coefficients must be >= 0")
            if isinstance(p.cohesion, bool) or not isinstance(p.cohesion, (int, float)) or \
                    not (math.isfinite(p.cohesion) and p.cohesion >= 0):
                raise InputError(f"pair {key}: cohesion must be a finite number >= 0 (Pa), found {p.cohesion!r}")
            norm[key] = p
        object.__setattr__(self, "pairs", norm)

    def id_of(self, name: str) -> int:
        for i, s in enumerate(self.solids):
            if s.name == name:
                return i
        raise InputError(f"no material named {name!r}; the table has {', '.join(s.name for s in self.solids)}")

    @classmethod
    def from_materials(cls, m: Materials) -> "MaterialTable":
        """Material 0 is the particle, then the walls in file order; pairs from ``contacts``."""
        solids = [SolidSpec(m.particle.name, m.particle.density.value, m.particle.youngs_modulus.value,
                            m.particle.poisson_ratio.value, m.particle.shear_modulus.value)]
        keys = ["particle"]
        for k, w in m.walls.items():
            solids.append(SolidSpec(w.name, w.density.value, w.youngs_modulus.value, w.poisson_ratio.value,
                                    w.shear_modulus.value))
            keys.append(k)
        pairs = {}
        for pair, c in m.contacts.items():
            a, b = pair.split("-")
            coh = getattr(c, "cohesion", None)
            pairs[(keys.index(a), keys.index(b))] = PairSpec(
                c.restitution.value, c.sliding_friction.value, c.rolling_friction.value,
                0.0 if coh is None else float(coh.value))
        return cls(tuple(solids), pairs)

    def arrays(self) -> dict[str, np.ndarray]:
        """Dense (nmat, nmat) float64 tables for the kernels.

        Keys: ``E_star`` (Pa), ``G_star`` (Pa), ``beta`` (1), ``mu_s``, ``mu_r``, ``cohesion`` (Pa),
        ``restitution`` (1), ``defined`` (1.0 where the pair has parameters; a contact of an
        undefined pair is an error at set-up).
        Formulas of docs/contact-law.md: 1/E* = Σ(1-ν²)/E, 1/G* = Σ(2-ν)/G.
        """
        n = len(self.solids)
        out = {k: np.zeros((n, n)) for k in ("E_star", "G_star", "beta", "mu_s", "mu_r", "cohesion", "restitution",
                                             "defined")}
        for a in range(n):
            for b in range(n):
                sa, sb = self.solids[a], self.solids[b]
                out["E_star"][a, b] = 1.0 / ((1 - sa.poisson_ratio ** 2) / sa.youngs_modulus
                                             + (1 - sb.poisson_ratio ** 2) / sb.youngs_modulus)
                out["G_star"][a, b] = 1.0 / ((2 - sa.poisson_ratio) / sa.G + (2 - sb.poisson_ratio) / sb.G)
                p = self.pairs.get((min(a, b), max(a, b)))
                if p is not None:
                    out["beta"][a, b] = beta_of(p.restitution)
                    out["mu_s"][a, b] = p.sliding_friction
                    out["mu_r"][a, b] = p.rolling_friction
                    out["cohesion"][a, b] = p.cohesion
                    out["restitution"][a, b] = p.restitution
                    out["defined"][a, b] = 1.0
        return out

    def rayleigh_time_step(self, material: int, radius: float) -> float:
        """Δt_R = π R sqrt(ρ/G) / (0.1631 ν + 0.8766), s."""
        s = self.solids[material]
        return math.pi * radius * math.sqrt(s.density / s.G) / (0.1631 * s.poisson_ratio + 0.8766)
