"""Time-step limits (METHOD.md section 1): advective CFL, viscous and gravity bounds.

    dt_cfl  = C h / max|v|          (C = fluid.cfl)
    dt_visc = 0.125 h^2 / nu
    dt_grav = 0.25 sqrt(h / |g|)

Adaptive mode takes ``min(SAFETY * min(dt_cfl, dt_visc, dt_grav), dt_max)`` each step, with the
scene dt as ``dt_max`` (so no step is longer than the coupling step); a run towards a target time
(the end of a coupling step) shortens its steps so that the last one ends on it (``landing_step``).
A fixed dt is checked before the run
against the viscous and gravity bounds and against the CFL bound of the initial velocity (and of
the free-fall speed over the fluid's height scale times ``FIXED_CFL_MARGIN``); during the run a
fixed dt that moves any particle by more than ``MAX_COURANT`` h in one step is reported as a
blow-up.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

#: adaptive dt = SAFETY * the smallest limit
SAFETY = 0.9
#: a fixed dt may exceed the a-priori CFL estimate (initial speed, free fall) by this factor
FIXED_CFL_MARGIN = 2.5
#: a particle moving more than this many h in one step is a blow-up
MAX_COURANT = 1.0
#: landing_step takes one step for an interval up to (1 + LANDING_SLACK) dt (rounding of t)
LANDING_SLACK = 1e-9


@njit(cache=True)
def max_speed(v):
    """max_i |v_i| over the rows of v (n, dim), 0 without rows: one serial pass (numpy's
    np.sqrt(np.max(np.sum(v * v, axis=1))) allocates two temporaries and took 0.75 ms per
    step for 25k particles)."""
    m = 0.0
    for i in range(v.shape[0]):
        s = 0.0
        for a in range(v.shape[1]):
            s += v[i, a] * v[i, a]
        m = max(m, s)
    return np.sqrt(m)


def viscous_limit(h, nu):
    """dt <= 0.125 h^2 / nu."""
    return 0.125 * h * h / nu


def gravity_limit(h, gravity):
    """dt <= 0.25 sqrt(h / |g|) (infinite without gravity)."""
    g = float(np.linalg.norm(gravity))
    return math.inf if g == 0.0 else 0.25 * math.sqrt(h / g)


def cfl_limit(h, vmax, cfl):
    """dt <= C h / max|v| (infinite at rest)."""
    return math.inf if vmax <= 0.0 else cfl * h / vmax


def stable_dt(*, h, nu, gravity, vmax, cfl):
    """The smallest of the three limits (no safety factor)."""
    return min(cfl_limit(h, vmax, cfl), viscous_limit(h, nu), gravity_limit(h, gravity))


def adaptive_dt(*, h, nu, gravity, vmax, cfl, dt_max):
    """SAFETY x the smallest limit, capped by dt_max."""
    return min(SAFETY * stable_dt(h=h, nu=nu, gravity=gravity, vmax=vmax, cfl=cfl), dt_max)


def landing_step(time, until, dt):
    """(step, end time) of a step of at most ``dt`` from ``time`` towards ``until``: the interval
    left is split into the fewest equal steps of at most dt, so that the steps land on
    ``until`` (the coupling step's end: the fluid hands over its loads, and takes the solid's
    motion, at the structure's time) without a sliver step at the end; the last one ends at
    ``until`` exactly."""
    left = until - time
    if not left > 0.0:
        raise ValueError(f"landing_step: time {time!r} is not before the target {until!r}")
    n = math.ceil(left / dt - LANDING_SLACK)
    if n <= 1:
        return left, until
    return left / n, time + left / n


def check_fixed_dt(*, dt, h, nu, gravity, v0max, height, cfl):
    """Reject a fixed dt above the stability limits before the run ("dt: ..." messages).

    ``height`` is the fluid's vertical extent; ``sqrt(2 g height)`` estimates the largest speed
    a collapsing column reaches.  The CFL estimate is allowed FIXED_CFL_MARGIN x C h / v.
    """
    if dt <= 0.0:
        raise ValueError(f"scene.dt: {dt} must be > 0")
    lim = viscous_limit(h, nu)
    if dt > lim:
        raise ValueError(f"scene.dt: {dt:g} s exceeds the viscous limit 0.125 h^2/nu = {lim:.4g} s "
                         f"(fluid.nu = {nu:g}, h = {h:g} m)")
    lim = gravity_limit(h, gravity)
    if dt > lim:
        raise ValueError(f"scene.dt: {dt:g} s exceeds the gravity limit 0.25 sqrt(h/g) = {lim:.4g} s")
    vest = max(v0max, math.sqrt(2.0 * float(np.linalg.norm(gravity)) * max(height, 0.0)))
    lim = FIXED_CFL_MARGIN * cfl_limit(h, vest, cfl)
    if dt > lim:
        raise ValueError(f"scene.dt: {dt:g} s exceeds the advective limit {FIXED_CFL_MARGIN:g} x "
                         f"C h / v = {lim:.4g} s (C = fluid.cfl = {cfl:g}, estimated speed "
                         f"{vest:.3g} m/s); lower dt or use fluid.dt_mode = 'adaptive'")
