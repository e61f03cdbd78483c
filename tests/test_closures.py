"""Interaction closures against independent formulas (Ergun 1952, Wen-Yu/Gidaspow, Stokes)."""

import math

import numpy as np
import pytest

from warp_sphdem.solvers.closures import (drag_coefficient, inertial_coefficient, particle_drag_force,
                                  schiller_naumann_terminal_velocity, terminal_velocity)

NU, RHO, D = 1.0e-6, 1000.0, 0.003


def test_inertial_coefficient_eq3():
    eps = np.array([0.3, 0.5, 1.0])
    np.testing.assert_allclose(inertial_coefficient(eps), 1 + 0.34 * (1 - eps) / eps, rtol=1e-6)


@pytest.mark.parametrize("eps", [0.35, 0.45, 0.6])
@pytest.mark.parametrize("u", [1e-4, 1e-2, 0.1])
def test_ergun_pressure_gradient(eps, u):
    # fixed bed, superficial velocity U = eps v_r: eq. 1 at rest gives -dP/dx = rho gamma = rho K v_r, which
    # must be Ergun's 150 mu (1-eps)^2 U / (eps^3 d^2) + 1.75 rho (1-eps) U^2 / (eps^3 d)
    vr = u / eps
    k = drag_coefficient(eps, vr)
    ergun = 150 * RHO * NU * (1 - eps) ** 2 * u / (eps ** 3 * D ** 2) + 1.75 * RHO * (1 - eps) * u * u / (eps ** 3 * D)
    assert RHO * k * vr == pytest.approx(ergun, rel=5e-3)  # the arctan blend leaves < 0.5 % at eps <= 0.6


def test_single_sphere_limit_is_standard_drag():
    # eps -> 1: F = pi d^2 / 8 rho C_d v^2 times eps^-1.65 (Wen-Yu's voidage function, eps K/(1-eps) form)
    for v in (1e-3, 0.05, 0.5):
        re = v * D / NU
        cd = 24 / re * (1 + 0.15 * re ** 0.687) if re <= 1000 else 0.43  # paper eq. 8-9
        eps = 0.9999
        f = particle_drag_force(eps, v)
        ref = math.pi * D ** 2 / 8 * RHO * cd * v * v * eps ** -1.65
        # the arctan blend decays like 1/(262.5 pi (eps - 0.8)): it still weighs the Ergun term by 0.6 % at
        # eps = 1, which moves the law by up to ~3 % from pure Wen-Yu there
        assert f == pytest.approx(ref, rel=3.5e-2)


def test_stokes_limit_finite_at_zero_speed():
    k0 = drag_coefficient(0.95, 0.0)
    assert np.isfinite(k0) and k0 > 0
    # Stokes: F = 3 pi mu d v for Re -> 0 (eps -> 1)
    v = 1e-7
    assert particle_drag_force(0.9999, v) == pytest.approx(3 * math.pi * RHO * NU * D * v, rel=1e-3)
    for eps in (0.2, 0.5, 0.8, 0.99):
        assert np.isfinite(drag_coefficient(eps, 0.0))


def test_continuous_across_switch():
    for v in (1e-3, 0.1, 1.0):
        lo, hi = drag_coefficient(0.8 - 1e-5, v), drag_coefficient(0.8 + 1e-5, v)
        assert abs(hi - lo) / max(lo, hi) < 1e-2
        eps = np.linspace(0.7, 0.9, 2001)
        k = drag_coefficient(eps, v)
        assert np.all(np.isfinite(k))
        assert np.max(np.abs(np.diff(k))) / k.max() < 0.01  # no jump larger than a smooth step


def test_terminal_velocity_reference():
    vt = schiller_naumann_terminal_velocity()
    # 3 mm sand grain (2600 kg/m^3) in water: Re ~ 1e3, v_t about 0.3-0.4 m/s with Schiller-Naumann
    assert 0.25 < vt < 0.45
    assert terminal_velocity(0.9) < vt  # hindered settling
