"""Liquid-bridge cohesion (paper section 3.6, eq. 29) - device functions used by the DEM contact kernel.

PLACEHOLDER SIGNATURES: the cohesion task replaces the bodies with the toroidal model of Sun & Sakai /
Lian, Thornton & Adams; the DEM contact kernel calls these names.
"""

import warp as wp


@wp.func
def rupture_distance(volume: float, contact_angle: float):
    """Lian et al. (1993): s_c = (1 + theta/2) V^(1/3), m."""
    return (1.0 + 0.5 * contact_angle) * wp.pow(wp.max(volume, 0.0), 1.0 / 3.0)


@wp.func
def liquid_bridge_force(r1: float, r2: float, gap: float, volume: float, contact_angle: float,
                        surface_tension: float):
    """Attractive bridge force magnitude in N (kappa not applied) for separation ``gap`` (m, <= 0 when the
    spheres overlap), bridge liquid volume ``volume`` (m^3); 0 past the rupture distance."""
    if volume <= 0.0 or gap > rupture_distance(volume, contact_angle):
        return 0.0
    r = 2.0 * r1 * r2 / (r1 + r2)
    return 2.0 * wp.pi * r * surface_tension * wp.cos(contact_angle)
