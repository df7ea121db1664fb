"""The DEM contact law (source study §2.3, eq. 6-13): the one place to change it.

The pair kernel and the plane kernel of :mod:`dem_core.engine.forces` call :func:`contact_force` with
the law's parameters as one :class:`ContactLaw` record; the time-step rule
(:func:`dem_core.engine.integrate.stable_time_step`) and the sliver warning
(:func:`dem_core.engine.limits.time_step_sliver`) take Lc and the contact stiffness from
:func:`contact_length` and :func:`contact_stiffness` here.

Why the kernels call this one function instead of taking the law as an argument: a numba kernel
specialised on a function argument is not served from numba's cache (measured with numba's
``cache=True``: the kernel recompiles in every new process, 3-4 s for a three-line kernel), and
the suite and every FMU load start new processes. Another law is a change of
:func:`contact_force` (and of :class:`ContactLaw` for new parameters), nowhere else.

Normal force (eq. 6-9), scalar along n, for overlap volume V, contact area A0:
    F_e   = Y V / Lc                                  (eq. 7, Y = smaller modulus of the pair)
    F_dn  = γ_n sqrt(Y m_red / Lc³) dV/dt             (eq. 8)
    F_coh = Y_coh A0  (rubble-rubble only)            (eq. 9)
    F_n   = max(F_e + F_dn, 0) - F_coh
- dV/dt is evaluated kinematically, dV/dt = -A0 (u·n) with u the velocity of b relative to a at
  the contact point (u includes rotation). Because n A0 is the gradient of V with respect to b's
  translation this is the exact rate for translation, needs no stored volume, and has no
  first-contact spike (a stored-volume difference would jump from 0 to V/dt on the first step).
- Damping can slow separation but never pulls (the max(., 0)): no artificial stickiness.
- Cohesion ATTRACTS: the source writes it inside F_n, but a cohesive bond must hold pieces
  together, so it is subtracted from the repulsion. It acts only while the pieces overlap
  (A0 > 0) and vanishes continuously with A0 when they part, so it does no net work over a
  closed contact cycle.

Tangential force (eq. 10-13), Cundall-Strack with history per pair:
    s ← |s| s_p/|s_p|, s_p = s - (s·n) n              (eq. 11-12, projection and rescaling)
    s ← s - k_t u_t dt,  k_t = Y_t Lc, Y_t = tangential_stiffness_ratio · Y
    F_dt = -γ_t sqrt(Y_t m_red Lc) u_t                 (eq. 13)
    F_t = s + F_dt, capped at μ |F_n| (Coulomb); when capped, the spring s is set to the capped
    F_t, so a sliding contact carries exactly μ|F_n|.
  μ of a pair is the smaller of the two bodies' friction coefficients; a plane contact takes
  the plane's own. The spring is zeroed when
  the contact opens.

Characteristic length Lc (not defined in the source): ``Lc = lc_factor · r_a r_b / (r_a + r_b)``
with r the volume-equivalent sphere radius (3V/4π)^(1/3); lc_factor = 4 by default, so two equal
pieces have Lc = 2r (their centre distance as spheres) and a piece against a plane or a large
structure has Lc → 4 r_a. Setting ``lc_fixed`` > 0 uses that constant for every contact.

Reduced mass m_red = 1/(1/m_a + 1/m_b); kinematic structures and planes count as infinite mass.
"""
from __future__ import annotations

import math
from collections import namedtuple

import numba as nb
import numpy as np

__all__ = ["ContactLaw", "contact_force", "contact_length", "contact_stiffness",
           "characteristic_length"]

#: The law's parameters, one record for the kernels (numba takes a namedtuple as one argument):
#: gamma_n, gamma_t damping ratios (eq. 8, 13), yt_ratio = Y_t / Y, coh_modulus Y_coh Pa (eq. 9,
#: rubble pairs only; planes and structures 0), lc_factor and lc_fixed m (Lc rule below).
ContactLaw = namedtuple("ContactLaw", "gamma_n gamma_t yt_ratio coh_modulus lc_factor lc_fixed")


@nb.njit(cache=True, inline="always")
def contact_length(radius_a, radius_b, lc_factor, lc_fixed):
    """Lc (m) of a contact of bodies with volume-equivalent radii radius_a, radius_b (m);
    radius_b = inf for a plane (Lc = lc_factor · r_a). lc_fixed > 0: that constant."""
    if lc_fixed > 0.0:
        return lc_fixed
    if radius_b == np.inf:
        return lc_factor * radius_a
    return lc_factor * radius_a * radius_b / (radius_a + radius_b)


@nb.njit(cache=True, inline="always")
def contact_stiffness(young, area, lc, yt_ratio):
    """Stiffest spring (N/m) of a contact: max(k_n, k_t), k_n = Y·A/Lc (eq. 7), k_t = Y_t·Lc
    (eq. 13); Y Pa, A m^2, Lc m."""
    return max(young * area / lc, yt_ratio * young * lc)


_contact_length_array = np.vectorize(contact_length.py_func, otypes=[float])
_contact_stiffness_array = np.vectorize(contact_stiffness.py_func, otypes=[float])


def characteristic_length(radius_a, radius_b, lc_factor=4.0, lc_fixed=0.0):
    """Lc (m) for scalars or arrays (broadcast) of radii (m): :func:`contact_length`."""
    if np.ndim(radius_a) == 0 and np.ndim(radius_b) == 0:
        return float(contact_length.py_func(float(radius_a), float(radius_b), float(lc_factor),
                                            float(lc_fixed)))
    return _contact_length_array(radius_a, radius_b, float(lc_factor), float(lc_fixed))


def stiffness(young, area, lc, yt_ratio):
    """:func:`contact_stiffness` (N/m) for arrays (broadcast)."""
    return _contact_stiffness_array(young, area, lc, float(yt_ratio))


@nb.njit(cache=True, inline="always")
def contact_force(volume, area, normal, u, pair, law, dt, spring, p):
    """Force (fx, fy, fz) N on b for one overlapping contact (eq. 6-13): overlap volume m^3,
    contact area m^2, unit normal (nx, ny, nz) from a into b, velocity u (ux, uy, uz) of b
    relative to a at the contact point m/s, the pair's (young Pa, Lc m, reduced mass kg,
    friction mu, cohesion modulus Pa), the law's damping ratios and Y_t / Y from ``law``
    (:class:`ContactLaw`), dt s; updates the tangential spring row spring[p] (N)."""
    nx, ny, nz = normal
    ux, uy, uz = u
    young, lc, m_red, mu, coh_modulus = pair
    gamma_n = law.gamma_n
    gamma_t = law.gamma_t
    yt_ratio = law.yt_ratio
    un = ux * nx + uy * ny + uz * nz
    dvdt = -area * un
    f_el = young * volume / lc
    f_damp = gamma_n * math.sqrt(young * m_red / (lc * lc * lc)) * dvdt
    f_n = max(f_el + f_damp, 0.0) - coh_modulus * area
    # tangential relative velocity
    tx = ux - un * nx
    ty = uy - un * ny
    tz = uz - un * nz
    # eq. 11-12: project the old spring onto the new tangent plane, keep its magnitude
    sx = spring[p, 0]
    sy = spring[p, 1]
    sz = spring[p, 2]
    s_mag = math.sqrt(sx * sx + sy * sy + sz * sz)
    sn = sx * nx + sy * ny + sz * nz
    px = sx - sn * nx
    py = sy - sn * ny
    pz = sz - sn * nz
    p_mag = math.sqrt(px * px + py * py + pz * pz)
    if p_mag > 1e-300:
        scale = s_mag / p_mag
        sx = px * scale
        sy = py * scale
        sz = pz * scale
    else:
        sx = 0.0
        sy = 0.0
        sz = 0.0
    young_t = yt_ratio * young
    k_t = young_t * lc
    sx -= k_t * tx * dt
    sy -= k_t * ty * dt
    sz -= k_t * tz * dt
    c_t = gamma_t * math.sqrt(young_t * m_red * lc)
    ftx = sx - c_t * tx
    fty = sy - c_t * ty
    ftz = sz - c_t * tz
    ft_mag = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
    cap = mu * abs(f_n)
    if ft_mag > cap:
        scale = cap / ft_mag
        ftx *= scale
        fty *= scale
        ftz *= scale
        sx = ftx
        sy = fty
        sz = ftz
    spring[p, 0] = sx
    spring[p, 1] = sy
    spring[p, 2] = sz
    return f_n * nx + ftx, f_n * ny + fty, f_n * nz + ftz
