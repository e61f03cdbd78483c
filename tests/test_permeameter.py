"""Permeameter (scenes/permeameter.toml): Ergun (1952) as the reference, the resistance the water feels in a
fixed packed bed, and the ``permeameter`` metric's contract. CPU device, small particle counts.

The flux-versus-gradient comparison of the whole scene against Ergun is the validation case
``permeameter`` (validation/permeameter/, coarse preset, which is the cheapest with a bed interior: see the
scene header); the tests here check the closure and the metric at sizes the suite affords.
"""

import math

import numpy as np
import pytest

from warp_sphdem.scene.config import from_dict
from warp_sphdem.scene.schema import Scene
from warp_sphdem.simulation import Simulation
from warp_sphdem.solvers.closures import ergun_coefficients, ergun_flux

RHO = 1000.0


def ergun_gradient(u, eps, d, rho, nu):
    """Ergun (1952), textbook form (the independent reference for the solver's law):
    dP/L = 150 mu (1-eps)^2 U / (eps^3 d^2) + 1.75 rho (1-eps) U^2 / (eps^3 d)."""
    return 150 * rho * nu * (1 - eps) ** 2 * u / (eps ** 3 * d ** 2) + 1.75 * rho * (1 - eps) * u * u / (eps ** 3 * d)


@pytest.mark.parametrize("eps, u", [(0.4764, 1e-4), (0.4764, 0.07), (0.40, 0.02), (0.6, 0.3)])
def test_ergun_flux_inverts_textbook_ergun(eps, u):
    d, nu = 0.003, 7e-6
    g = ergun_gradient(u, eps, d, RHO, nu)
    assert ergun_flux(g, eps, d, RHO, nu) == pytest.approx(u, rel=1e-9)
    a, b = ergun_coefficients(eps, d, RHO, nu)
    assert a * u + b * u * u == pytest.approx(g, rel=1e-12)
    assert ergun_flux(0.0, eps, d, RHO, nu) == 0.0


def test_resistance_in_bed_water_is_ergun():
    # a fixed bed (cubic lattice of spacing s, grains d < s) filled with water moving at a uniform Darcy
    # (superficial) velocity U: the resistance per unit mass the coupling hands to the water must be Ergun's
    # gradient / rho_f at U (eq. 1 in the Darcy velocity, eq. 7 with v_r = U / eps intrinsic). Grain size
    # chosen so that the 4 x 4 x 8 water lattice in the pores holds eps rho_f per bulk volume.
    s, d, nu, u = 0.003, 0.002931, 7e-6, 0.05
    eps = 1.0 - math.pi / 6.0 * (d / s) ** 3
    w, L = 0.015, 0.030
    data = {
        "scene": {"name": "test-permeameter"},
        "modules": {"gravity": True, "dem": True, "sph": True, "coupling": True},
        "domain": {"lo": [0, 0, 0], "hi": [w, w, L], "walls": ["x-", "x+", "y-", "y+", "z-", "z+"]},
        "soil": {"diameter": d},
        "water": {"spacing": s, "kinematic_viscosity": nu},
        "coupling": {"porosity_min": 0.3},
        "time": {"end": 1.0, "output_interval": 0.01},
        "regions": [
            {"phase": "soil", "shape": "box", "lo": [0, 0, 0], "hi": [w, w, L], "fixed": True, "spacing": s},
            {"phase": "water", "shape": "box", "lo": [0, 0, 0], "hi": [w, w, L], "porosity": eps,
             "velocity": [0.0, 0.0, -u]},
        ],
    }
    sim = Simulation(from_dict(Scene, data, src="test"), "cpu", log=lambda m: None)
    pw = sim.water
    x = pw.x.numpy()[: pw.count]
    m = pw.mass.numpy()[: pw.count].astype(np.float64)
    gam = pw.fields["resistance"].numpy()[: pw.count].astype(np.float64)
    e = pw.fields["porosity"].numpy()[: pw.count]
    reach = 2.4 * s
    core = (x[:, 2] > reach) & (x[:, 2] < L - reach)
    assert core.sum() >= 32
    np.testing.assert_allclose(e[core], eps, rtol=0.01)
    # the coupling trims the set-up masses to the kernel density (a few %): the water still fills the pores
    assert m.sum() / RHO / (w * w * L) == pytest.approx(eps, rel=0.05)
    expected = ergun_gradient(u, eps, d, RHO, nu) / RHO  # m/s^2, upward against the downward flow
    felt = float((m[core] * gam[core, 2]).sum() / m[core].sum())  # K v_r: negative for the downward flow, subtracted in eq. 16
    assert felt == pytest.approx(-expected, rel=0.05)
    # the intrinsic velocity matters: with the Darcy velocity as v_r the linear term alone would be eps x less
    a, b = ergun_coefficients(eps, d, RHO, nu)
    assert abs(felt) > 1.5 * (a * eps * u + b * (eps * u) ** 2) / RHO
