"""The one physics of the IP02: cart, DC motor and pendulum (LABBOOK section 1).

State ``(x, xdot, theta, thetadot)`` in m, m/s, rad, rad/s; theta is measured from
upright, positive when the top leans toward +x (hanging is theta = pi). Input: motor
voltage V. The motor force on the cart is

    Fa = c V - b xdot - (Kg^2 Jm / r^2) xddot,   c = Kg Kt / (r Rm),  b = Kg^2 Kt Km / (r^2 Rm)

and the rigid-body equations of a uniform rod on the cart (J = 4/3 m Lp^2 about the pivot)

    (M + m) xddot + m Lp (thetaddot cos theta - thetadot^2 sin theta) = Fa + F_cart
    m Lp cos theta xddot + (4/3) m Lp^2 thetaddot - m g Lp sin theta = -Bp thetadot + tau

with F_cart the friction force on the cart and tau an external torque at the pivot.
Eliminating thetaddot gives one scalar equation for xddot, ``(mass) xddot = drive +
F_cart``; :func:`cart_balance` returns both sides, so a simulator can decide whether
static friction holds the cart before it integrates. Everything else in labcli (linear
models, transfer functions, the simulator) derives from :func:`cart_balance` and
:func:`accelerations`. Functions accept arrays of states (batch of rigs) and complex
values (for exact complex-step linearisation).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from labcli.params import Plant

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray


def cart_terms(xdot, theta, thetadot, volts, M, m, Lp, g, rotor, b, c, Bp, tau, pendulum):
    """The equations themselves, in plain arithmetic on scalars or arrays.

    ``(mass) xddot = drive + F_cart``: returns ``(drive, mass)``. Written once here and
    used by :func:`cart_balance` (numpy, batches, complex step) and compiled as it is
    for the simulator's kernel, so there is one source of physics.
    """
    drive = c * volts - b * xdot
    if not pendulum:
        return drive, M + rotor + 0.0 * drive
    sin = np.sin(theta)
    cos = np.cos(theta)
    drive = (
        drive
        + m * Lp * thetadot**2 * sin
        - 0.75 * m * g * sin * cos
        + 0.75 * cos * (Bp * thetadot - tau) / Lp
    )
    mass = M + m + rotor - 0.75 * m * cos**2
    return drive, mass


def pendulum_terms(theta, thetadot, xddot, m, Lp, g, Bp, tau):
    """Angular acceleration of the rod given the cart's, in plain arithmetic [rad/s^2]."""
    return 0.75 / Lp * (g * np.sin(theta) - np.cos(theta) * xddot) + 0.75 * (
        tau - Bp * thetadot
    ) / (m * Lp**2)


def cart_balance(
    state: NDArray,
    volts: ArrayLike,
    plant: Plant,
    pivot_damping: float = 0.0,
    pivot_torque: ArrayLike = 0.0,
    pendulum: bool = True,
) -> tuple[NDArray, NDArray]:
    """The cart's equation of motion after eliminating the pendulum's acceleration.

    Parameters
    ----------
    state
        Array ``(..., 4)``: x [m], xdot [m/s], theta [rad], thetadot [rad/s].
    volts
        Motor voltage [V], broadcast against ``state[..., 0]``.
    plant
        Physical parameters.
    pivot_damping
        Viscous damping at the pivot Bp [N*m*s/rad].
    pivot_torque
        External torque on the pendulum [N*m] (a push).
    pendulum
        False for the cart alone (Labs 3 and 4): the rod is removed.

    Returns
    -------
    drive, mass
        ``mass * xddot = drive + F_cart``, with F_cart the cart friction [N]; drive in N,
        mass in kg.
    """
    p = plant
    return cart_terms(
        state[..., 1],
        state[..., 2],
        state[..., 3],
        np.asarray(volts),
        p.M,
        p.m,
        p.Lp,
        p.g,
        p.rotor_mass,
        p.back_emf_damping,
        p.force_per_volt,
        pivot_damping,
        np.asarray(pivot_torque),
        pendulum,
    )


def pendulum_acceleration(
    state: NDArray,
    xddot: NDArray,
    plant: Plant,
    pivot_damping: float = 0.0,
    pivot_torque: ArrayLike = 0.0,
) -> NDArray:
    """Angular acceleration of the rod given the cart's acceleration [rad/s^2]."""
    p = plant
    return pendulum_terms(
        state[..., 2], state[..., 3], xddot, p.m, p.Lp, p.g, pivot_damping, np.asarray(pivot_torque)
    )


def accelerations(
    state: NDArray,
    volts: ArrayLike,
    plant: Plant,
    cart_force: ArrayLike = 0.0,
    pivot_damping: float = 0.0,
    pivot_torque: ArrayLike = 0.0,
    pendulum: bool = True,
) -> tuple[NDArray, NDArray]:
    """Cart and pendulum accelerations (xddot [m/s^2], thetaddot [rad/s^2]).

    ``cart_force`` is the friction force acting on the cart [N] (zero on the design model).
    """
    drive, mass = cart_balance(state, volts, plant, pivot_damping, pivot_torque, pendulum)
    xddot = (drive + np.asarray(cart_force)) / mass
    if not pendulum:
        return xddot, np.zeros_like(xddot)
    return xddot, pendulum_acceleration(state, xddot, plant, pivot_damping, pivot_torque)


def derivatives(
    state: NDArray,
    volts: ArrayLike,
    plant: Plant,
    cart_force: ArrayLike = 0.0,
    pivot_damping: float = 0.0,
    pivot_torque: ArrayLike = 0.0,
    pendulum: bool = True,
) -> NDArray:
    """Time derivative of the state ``(..., 4)`` under a voltage held constant."""
    xddot, thetaddot = accelerations(
        state, volts, plant, cart_force, pivot_damping, pivot_torque, pendulum
    )
    return np.stack([state[..., 1], xddot, state[..., 3], thetaddot], axis=-1)


def linearise(plant: Plant, pendulum: bool = True, theta0: float = 0.0) -> tuple[NDArray, NDArray]:
    """A and B of the design model about the rest state at ``theta0`` (upright: 0).

    The Jacobians are taken by complex-step differentiation of :func:`derivatives`, which
    is exact to rounding, so the linear model is the nonlinear one's and no other.

    Returns
    -------
    A, B
        ``(4, 4)`` and ``(4, 1)`` for the cart with pendulum; ``(2, 2)`` and ``(2, 1)``
        (state x, xdot) for the cart alone.
    """
    h = 1e-30
    x0 = np.array([0.0, 0.0, theta0, 0.0])
    A = np.empty((4, 4))
    for j in range(4):
        dx = x0.astype(complex)
        dx[j] += 1j * h
        A[:, j] = derivatives(dx, 0.0, plant, pendulum=pendulum).imag / h
    B = (derivatives(x0.astype(complex), 1j * h, plant, pendulum=pendulum).imag / h)[:, None]
    if not pendulum:
        return A[:2, :2].copy(), B[:2].copy()
    return A, B


def output_matrix(pendulum: bool = True) -> NDArray:
    """C of the measured outputs: (x, theta) with the pendulum, x alone without."""
    if pendulum:
        return np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return np.array([[1.0, 0.0]])


def cart_transfer_function(plant: Plant) -> tuple[NDArray, NDArray]:
    """X(s)/V(s) of the cart alone as monic-denominator polynomials (num, den).

    Derived from the linear cart model: ``num = [B1]``, ``den = [1, -A11, -A10]``, which
    is ``r Kg Kt / ((M r^2 Rm + Jm Rm Kg^2) s^2 + Kt Km Kg^2 s)`` normalised (LABBOOK 1).
    """
    A, B = linearise(plant, pendulum=False)
    return np.array([B[1, 0]]), np.array([1.0, -A[1, 1], -A[1, 0]])


def pendulum_energy(theta: ArrayLike, thetadot: ArrayLike, plant: Plant) -> NDArray:
    """E = 1/2 J thetadot^2 + m g Lp (cos theta - 1) [J]: 0 upright at rest.

    Hanging at rest the energy is -2 m g Lp.
    """
    th = np.asarray(theta)
    return 0.5 * plant.pendulum_inertia * np.asarray(thetadot) ** 2 + plant.m * plant.g * (
        plant.Lp * (np.cos(th) - 1.0)
    )
