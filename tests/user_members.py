"""A law and observers of a user's own, written outside the package as docs/extending.md
shows: what tests/test_members.py runs through every entry point."""

from __future__ import annotations

import numpy as np

import dobc


class SlidingMode(dobc.Law):
    """τ = M_n (q̈_d + Λ Ė) + C_n (q̇_d + Λ E) + G_n + K tanh(s/φ) + d̂,  s = Ė + ΛE:
    nonlinear in the error (a boundary layer of width φ)."""

    name = "user_sliding_mode"
    gains = ("lam", "k", "phi")

    def vectors(E, Ed, v_d, a_d, lam, k, phi):
        return a_d + lam * Ed, v_d + lam * E

    def torque(Mw, Cx, G, E, Ed, dhat, lam, k, phi):
        return Mw + Cx + G + k * np.tanh((Ed + lam * E) / phi) + dhat

    @staticmethod
    def design(robot, omega, zeta, dt):
        m = np.diag(robot.mass_matrix(robot.reference_configuration))
        return {"lam": np.full(robot.nv, omega), "k": 2.0 * m * omega * 0.05, "phi": 0.05}


class PDPlusLike(dobc.Law):
    """PD+ as a member: the built-in `dobc.PDPlusController`'s equations, term for term."""

    name = "user_pd_plus"
    gains = ("kp", "kd")

    def vectors(a_d, v_d):
        return a_d, v_d

    def torque(Mw, Cx, G, E, Ed, dhat, kp, kd):
        return Mw + Cx + G + kp * E + kd * Ed + dhat


class Momentum(dobc.ObserverLaw):
    """The generalised-momentum observer, which is the torque NDOB."""

    name = "user_momentum"
    gains = ("L",)

    def estimate(z, Mv, L):
        return z - L * Mv

    def rate(z, tau, CTv, G, dhat, L):
        return L * (tau + CTv - G - dhat)


class TwoState(dobc.ObserverLaw):
    """A second-order NDOB: d̂ = z0 − L0 M_n q̇ and ξ = z1 − L1 M_n q̇ with
    ż0 = L0 (τ + C_nᵀ q̇ − G_n − d̂) + ξ,  ż1 = L1 (τ + C_nᵀ q̇ − G_n − d̂), so that the
    error e = d − d̂ obeys ë + L0 ė + L1 e = d̈: a ramp is followed without error."""

    name = "user_two_state"
    gains = ("L0", "L1")
    states = 2
    bandwidth = "L0"

    def estimate(z0, z1, Mv, L0, L1):
        return z0 - L0 * Mv

    def rate(z0, z1, tau, CTv, G, dhat, Mv, L0, L1):
        innovation = tau + CTv - G - dhat
        return L0 * innovation + z1 - L1 * Mv, L1 * innovation

    def initial(dhat0, Mv, L0, L1):  # d̂ = d̂₀ and ξ = 0
        return dhat0 + L0 * Mv, L1 * Mv

    @staticmethod
    def design(robot, bandwidth, dt):
        return {"L0": 2.0 * bandwidth, "L1": bandwidth**2}


class NoDesign(dobc.Law):
    name = "user_no_design"
    gains = ("kp",)

    def vectors(a_d, v_d):
        return a_d, v_d

    def torque(Mw, Cx, G, E, kp, dhat):
        return Mw + Cx + G + kp * E + dhat
