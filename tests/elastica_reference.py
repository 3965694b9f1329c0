"""The inextensible elastica under a dead tip force (shooting), the closed form both rods are tested against."""

import math

from scipy.integrate import solve_ivp
from scipy.optimize import brentq


def elastica_tip(L, EI, F):
    """Inextensible elastica, clamped at s = 0 along z, dead tip force F along x: EI θ'' = −F cos θ,
    θ(0) = 0, θ'(L) = 0 (shooting on θ'(0)). Returns the tip (x, z)."""
    def shoot(k0):
        sol = solve_ivp(lambda s, y: [y[1], -F / EI * math.cos(y[0]), math.sin(y[0]), math.cos(y[0])],
                        (0.0, L), [0.0, k0, 0.0, 0.0], rtol=1e-10, atol=1e-12)
        return sol.y[:, -1]

    k0 = brentq(lambda k: shoot(k)[1], 1e-9, F * L / EI)
    _, _, x, z = shoot(k0)
    return x, z
