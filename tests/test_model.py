"""The one physics: linearisation against the lab book's numbers (LABBOOK section 1)."""

import numpy as np
import pytest

from labcli.model import (
    accelerations,
    cart_transfer_function,
    derivatives,
    linearise,
    output_matrix,
    pendulum_energy,
)

A_BOOK = np.array([[0, 1, 0, 0], [0, -6.8123, -1.4973, 0], [0, 0, 0, 1], [0, 15.4731, 25.6828, 0]])
B_BOOK = np.array([[0], [1.5226], [0], [-3.4583]])


def test_linearisation_gives_the_lab_book_A_and_B(params):
    A, B = linearise(params.plant)
    nz = A_BOOK != 0
    assert np.all(np.abs(A[nz] - A_BOOK[nz]) / np.abs(A_BOOK[nz]) < 1e-4)
    assert np.all(A[~nz] == 0)
    assert np.all(np.abs(B[[1, 3]] - B_BOOK[[1, 3]]) / np.abs(B_BOOK[[1, 3]]) < 1e-4)


def test_linearisation_equals_the_closed_form(params):
    p = params.plant
    a, b, c = p.a, p.back_emf_damping, p.force_per_volt
    A, B = linearise(p)
    assert A[1, 1] == pytest.approx(-a * b, rel=1e-12)
    assert A[1, 2] == pytest.approx(-0.75 * p.m * p.g * a, rel=1e-12)
    assert A[3, 1] == pytest.approx(0.75 * a * b / p.Lp, rel=1e-12)
    assert A[3, 2] == pytest.approx((1 + 0.75 * a * p.m) * 0.75 * p.g / p.Lp, rel=1e-12)
    assert B[1, 0] == pytest.approx(a * c, rel=1e-12)
    assert B[3, 0] == pytest.approx(-0.75 * a * c / p.Lp, rel=1e-12)


def test_open_loop_eigenvalues(params):
    A, _ = linearise(params.plant)
    eig = np.sort(np.linalg.eigvals(A).real)
    assert eig == pytest.approx([-7.5515, -4.1290, 0.0, 4.8682], abs=1e-4)


def test_cart_transfer_function(params):
    num, den = cart_transfer_function(params.plant)
    assert num[0] == pytest.approx(1.604, abs=5e-4)
    assert den[1] == pytest.approx(7.177, abs=5e-4)
    assert den[2] == 0


def test_hanging_is_an_equilibrium_and_upright_falls(params):
    hanging = np.array([0.0, 0.0, np.pi, 0.0])
    assert np.allclose(derivatives(hanging, 0.0, params.plant), 0, atol=1e-12)
    leaning = np.array([0.0, 0.0, 0.01, 0.0])
    assert derivatives(leaning, 0.0, params.plant)[3] > 0  # leans further toward +x


def test_voltage_pushes_cart_forward_and_pendulum_back(params):
    xdd, thdd = accelerations(np.zeros(4), 1.0, params.plant)
    assert xdd > 0 and thdd < 0


def test_batch_of_states(params):
    states = np.random.default_rng(1).normal(size=(5, 4))
    out = derivatives(states, np.arange(5.0), params.plant)
    for i in range(5):
        assert np.allclose(out[i], derivatives(states[i], float(i), params.plant))


def test_energy_zero_upright_and_minus_2mgl_hanging(params):
    p = params.plant
    assert pendulum_energy(0.0, 0.0, p) == 0
    assert pendulum_energy(np.pi, 0.0, p) == pytest.approx(-2 * p.m * p.g * p.Lp)


def test_cart_alone_model_has_no_pendulum_states(params):
    A, B = linearise(params.plant, pendulum=False)
    assert A.shape == (2, 2) and B.shape == (2, 1)
    assert output_matrix(False).shape == (1, 2)
