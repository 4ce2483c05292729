import control
import numpy as np
import pytest
from scipy.signal import cont2discrete

from labcli.linear import discretise, responses, settle_horizon


def test_discretisation_matches_scipy():
    A = np.array([[0, 1.0], [-25.0, -7.0]])
    B = np.array([[0.0], [25.0]])
    Phi, Gamma = discretise(A, B, 1e-3)
    ref = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), 1e-3, method="zoh")
    assert np.allclose(Phi, ref[0], atol=1e-14) and np.allclose(Gamma, ref[1], atol=1e-14)


def test_step_simulation_matches_python_control_and_batches():
    A = np.array([[[0, 1.0], [-k, -7.0]] for k in (10.0, 30.0)])
    B = np.array([[[0.0], [k]] for k in (10.0, 30.0)])
    t = np.arange(0, 2, 1e-3)
    C = np.array([[[1.0, 0.0]]] * 2)
    D = np.zeros((2, 1))
    out = responses(A, B, C, D, np.ones(len(t)), 1e-3)
    for i, k in enumerate((10.0, 30.0)):
        ref = control.step_response(control.tf([k], [1, 7, k]), t).outputs
        assert np.abs(out[i, 0] - ref).max() < 1e-9


def test_settle_horizon():
    assert settle_horizon(np.array([-1.0, -10.0])) == pytest.approx(20.0)
    assert settle_horizon(np.array([-100.0])) == 2.0


@pytest.mark.parametrize("order", [1, 2, 4])
def test_the_compiled_recursive_filter_is_scipys_lfilter(order):
    from scipy.signal import lfilter

    from labcli.linear import _iir, at_rest, recursive_filter

    rng = np.random.default_rng(order)
    poles = rng.uniform(0.5, 0.99, order)
    a = np.real(np.poly(poles))
    b = rng.normal(size=order + 1)
    x = rng.normal(size=5000)
    ref = lfilter(b, a, x)
    assert np.abs(recursive_filter()(b, a, x, at_rest(b)) - ref).max() < 1e-10 * np.abs(ref).max()
    assert np.abs(_iir(b, a, x, at_rest(b)) - ref).max() < 1e-10 * np.abs(ref).max()


@pytest.mark.parametrize("scale", [1e-3, 0.1, 1.0, 10.0, 100.0])
def test_expm_is_scipys(scale):
    from scipy.linalg import expm as scipy_expm

    from labcli.linear import expm

    rng = np.random.default_rng(7)
    A = rng.standard_normal((40, 6, 6)) * scale
    ours = expm(A)
    theirs = np.array([scipy_expm(a) for a in A])
    size = np.abs(theirs).max(axis=(-1, -2), keepdims=True)
    assert np.max(np.abs(ours - theirs) / size) < 1e-10
