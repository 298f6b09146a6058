"""Sheet materials: what gives the string-driven simulation its forces in newtons.

The prism model (:mod:`planner.sim.primo`) has no units of force: multiplying the sheet's
energy and the threads' stiffness by one factor leaves every shape unchanged. A material
fixes that factor. Its plate bending stiffness

    D = E t^3 / (12 (1 - nu^2))          (N mm, with E in N/mm^2 and t in mm)

is matched to the prism term of the panels: bending a hinge between two faces by a small
angle theta stores ``lam w h^2 theta^2 / 3`` in the model (``w = |e|^2 / (A_i + A_j)``, h the
prism half-height, lam eq. 11's lambda; the M1 (x) M1 quadrature of the prism side faces)
and ``(3/2) D w theta^2`` in the discrete plate (the hinge energy of Grinspun et al. 2003,
"Discrete shells", integrated mean curvature over the edge's third of the two faces). One
unit of model energy is therefore ``4.5 D / (lam h^2)`` N mm (see
:func:`newtons_per_model_unit`), and a thread's pull in model units (energy per mm of
thread) times that factor is its tension in N. Creases keep their precreasing (a prism
height ``crease_height`` times the panels'), so they are as much weaker in newtons as in the
model.

Presets (:data:`MATERIALS`): a plain table with units and sources. Paper thickness is its
grammage over an apparent density of 0.8 g/cm^3 (uncoated printing and drawing papers
are 0.7-0.9 g/cm^3, ISO 534 caliper); its Young's modulus 4 GPa is the geometric mean of
machine and cross direction of such papers (about 5-7 and 2-3 GPa; K. Niskanen (ed.),
*Paper Physics*, 2nd ed., ch. 5), Poisson's ratio 0.3 (in-plane, same source). Aluminium:
E = 69 GPa, nu = 0.33 (1xxx and 3xxx sheet alloys, ASM Handbook vol. 2; MatWeb).
"""
from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_MATERIAL", "MATERIALS", "Material", "get_material", "newtons_per_model_unit"]


@dataclass(frozen=True)
class Material:
    """An isotropic thin sheet.

    Attributes
    ----------
    name : str
        Preset name (``stringfold plan --material NAME``).
    youngs_modulus_pa : float
        E (Pa).
    thickness_mm : float
        t (mm).
    poisson_ratio : float
        nu.
    source : str
        Where the figures come from.
    """

    name: str
    youngs_modulus_pa: float
    thickness_mm: float
    poisson_ratio: float
    source: str

    @property
    def bending_stiffness_n_mm(self) -> float:
        """Plate bending stiffness D = E t^3 / (12 (1 - nu^2)) in N mm (N m^2/m x 1000)."""
        e_n_mm2 = self.youngs_modulus_pa * 1e-6
        return e_n_mm2 * self.thickness_mm**3 / (12.0 * (1.0 - self.poisson_ratio**2))

    def document(self) -> dict:
        """JSON-ready: the fields, D, and their units (as plan.json's ``material``)."""
        out = asdict(self)
        out["bending_stiffness_n_mm"] = round(self.bending_stiffness_n_mm, 6)
        return out


_PAPER = ("grammage / 0.8 g/cm^3 (ISO 534 caliper of uncoated paper); E: geometric mean of "
          "MD and CD (Niskanen, Paper Physics, 2nd ed., ch. 5)")
_ALU = "E and nu of 1xxx/3xxx sheet aluminium (ASM Handbook vol. 2; MatWeb)"

#: Presets by name: E (Pa), t (mm), nu.
MATERIALS: dict[str, Material] = {m.name: m for m in (
    Material("paper-80gsm", 4.0e9, 0.100, 0.30, _PAPER),     # copy paper
    Material("paper-160gsm", 4.0e9, 0.200, 0.30, _PAPER),    # drawing paper, light card
    Material("paper-300gsm", 4.0e9, 0.375, 0.30, _PAPER),    # card
    Material("aluminium-0.1mm", 69.0e9, 0.100, 0.33, _ALU),  # foil / shim
    Material("aluminium-0.3mm", 69.0e9, 0.300, 0.33, _ALU),  # thin sheet (the paper's Fig. 1)
)}

#: What a plan without a material (older plan.json files included) is made of.
DEFAULT_MATERIAL = "paper-160gsm"


def get_material(name: str | None) -> Material:
    """The preset called ``name`` (None: :data:`DEFAULT_MATERIAL`).

    Raises
    ------
    InputError
        No such preset (the message lists them).
    """
    key = DEFAULT_MATERIAL if name is None else str(name).strip().lower()
    try:
        return MATERIALS[key]
    except KeyError:
        raise InputError(f"unknown material {name!r}; one of {', '.join(MATERIALS)}") from None


def newtons_per_model_unit(model, material: Material) -> float:
    """N mm of plate bending energy per unit of the prism model's energy (equally, N of
    thread tension per unit of the model's pull; see the module docstring).

    Parameters
    ----------
    model : PrismModel
        The sheet; its panels (interior edges of full prism height) carry the match.

    Returns
    -------
    float
        ``4.5 D / (lam h^2)``, read off the model's own edge weights (N/mm).
    """
    from .primo import M1, M_PRISM

    w = model.W[:, 0, 0] / M1[0, 0]  # |e|^2 / (A_i + A_j)
    prism = model.W[:, 2, 2] / M_PRISM[0, 0]  # lam * w * bend
    hinge = prism * model.h**2 / 3.0  # model energy per rad^2 of hinge
    panel = (hinge > 0) & np.isclose(model.h, model.h.max()) if len(model.h) else hinge > 0
    if not panel.any():
        return float("nan")
    ratio = 1.5 * material.bending_stiffness_n_mm * w[panel] / hinge[panel]
    return float(np.median(ratio))
