import numpy as np
import pytest

from labcli.signals import ExpSine, Pulse, Sawtooth, Sine, Step, Triangle, peak


def test_step():
    assert Step(0.15).values(np.array([0.0, 1.0])).tolist() == [0.15, 0.15]
    assert Step(0.15, start=0.5).values(0.2) == 0.0


def test_pulse_duty_and_period():
    p = Pulse(0.075, period=3.0, duty=0.5)
    t = np.arange(0, 3, 1e-3)
    assert np.mean(p.values(t) > 0) == pytest.approx(0.5, abs=1e-3)


def test_triangle_and_sawtooth_start_at_zero_and_reach_amplitude():
    tri = Triangle(0.05, 0.5)
    assert tri.values(0.0) == pytest.approx(0.0)
    assert tri.values(0.5) == pytest.approx(0.05)
    assert tri.values(1.5) == pytest.approx(-0.05)
    saw = Sawtooth(0.05, 0.5)
    assert saw.values(0.0) == pytest.approx(0.0)
    assert saw.values(0.999) == pytest.approx(0.05, abs=1e-3)


def test_sine_and_decaying_sine():
    assert Sine(0.1, 2.0).values(np.pi / 4) == pytest.approx(0.1)
    e = ExpSine()
    assert e.values(np.pi / 8) == pytest.approx(0.15 * np.exp(-0.5 * np.pi / 8))
    assert peak(Sine(0.1, 1.0), 10.0) == pytest.approx(0.1, abs=1e-6)
