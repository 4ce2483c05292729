"""Pole placement, observer and LQR design against the lab book (LABBOOK 3, 6a to 6c)."""

import numpy as np
import pytest

from labcli.errors import UsageError
from labcli.model import linearise, output_matrix
from labcli.state_feedback import (
    LqrWeights,
    ackermann,
    check_poles,
    convergence_time,
    ctrb,
    initial_response,
    lqr,
    observer_gain,
    obsv,
    parse_poles,
)

POLES = [-1.9 + 10j, -1.9 - 10j, -1.6 + 1.3j, -1.6 - 1.3j]
OBS = [-10 + 15j, -10 - 15j, -12 + 17j, -12 - 17j]


@pytest.fixture(scope="module")
def AB(params):
    return linearise(params.plant)


def test_ackermann_gives_the_lab_book_K(AB):
    A, B = AB
    K = ackermann(A, B, POLES)
    assert K[0] == pytest.approx([-12.9796, -14.7230, -47.8456, -6.5363], abs=0.002)
    assert sorted(np.linalg.eigvals(A - B @ K), key=lambda z: (z.real, z.imag)) == pytest.approx(
        sorted(POLES, key=lambda z: (z.real, z.imag)), abs=1e-8
    )


def test_ackermann_takes_repeated_poles(AB):
    A, B = AB
    K = ackermann(A, B, [-3, -3, -3, -3])
    assert np.real(np.poly(A - B @ K)) == pytest.approx(np.poly([-3, -3, -3, -3]), rel=1e-8)


def test_ranks(AB):
    A, B = AB
    assert np.linalg.matrix_rank(ctrb(A, B)) == 4
    assert np.linalg.matrix_rank(obsv(A, output_matrix())) == 4


def test_observer_places_its_eigenvalues_within_1e_6(AB):
    A, _ = AB
    C = output_matrix()
    L, method = observer_gain(A, C, OBS)
    assert L.shape == (4, 2) and "place_poles" in method
    eig = sorted(np.linalg.eigvals(A - L @ C), key=lambda z: (z.real, z.imag))
    assert (
        np.abs(np.array(eig) - np.array(sorted(OBS, key=lambda z: (z.real, z.imag)))).max() < 1e-6
    )


def test_observer_errors_vanish_within_a_second(AB):
    A, _ = AB
    C = output_matrix()
    L, _ = observer_gain(A, C, OBS)
    t, err, _ = initial_response(A - L @ C, np.zeros((1, 4)), [0.1, 0, np.radians(5), 0], 3.0)
    assert convergence_time(t, err) < 1.0


def test_lqr_nominal_case_matches_the_lab_book(AB):
    A, B = AB
    w = LqrWeights()
    K = lqr(A, B, w.Q, w.R)
    book = np.array([-26.6667, -37.1181, -199.7526, -24.9838])
    assert np.abs((K[0] - book) / book).max() < 5e-4
    poles = np.linalg.eigvals(A - B @ K)
    for p in (-17.4065 + 15.9454j, -0.9430 + 0.8569j):
        assert np.min(np.abs(poles - p)) / abs(p) < 5e-3
    _, x, u = initial_response(A - B @ K, K, [0.3, 0, 0.05, 0], 10.0)
    assert np.abs(x[:, 0]).max() == pytest.approx(0.3456, rel=5e-3)
    assert np.abs(x[:, 2]).max() == pytest.approx(0.0514, rel=5e-3)
    assert np.abs(u).max() == pytest.approx(17.988, rel=5e-3)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("-1.9+10j,-1.9+10j,-1.6+1.3j,-1.6-1.3j", "has no conjugate"),
        ("-1,-2,-3", "3 poles given, the model has 4 states"),
        ("1,-2,-3,-4", "is not in the left half-plane"),
        ("-1,-2,x,-4", "'x' is not a complex number"),
    ],
)
def test_bad_pole_sets(text, message):
    with pytest.raises(UsageError, match=message):
        check_poles(parse_poles(text), 4)


def test_unstable_poles_are_allowed_when_asked():
    assert len(check_poles(parse_poles("1,-2,-3,-4"), 4, allow_unstable=True)) == 4
    assert parse_poles("-1.6+1.3i,-1.6-1.3i")[0] == -1.6 + 1.3j


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"q1": -1.0}, "--q1: a state weight must be zero or positive, got -1"),
        ({"r": 0.0}, "--r: the input weight must be positive, got 0"),
        ({"us": 0.0}, "--us: a scale must be positive"),
    ],
)
def test_bad_weights(kwargs, message):
    with pytest.raises(UsageError, match=message):
        LqrWeights(**kwargs).check()
