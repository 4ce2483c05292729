"""Design on the model reproduces the lab book's (model) numbers."""

import pytest

from labcli.design import complex_pairs, design_proportional, predict_step


def test_k_16_2_predicts_the_lab_book_response(params):
    d = design_proportional(params.plant, 16.2)
    metrics, pred = predict_step(d, 0.15, rate=1000, duration=3)
    assert metrics.rise_time == pytest.approx(0.4195, abs=0.002)
    assert metrics.overshoot == pytest.approx(4.44, abs=0.02)
    assert len(pred.t) == 3000 and pred.x[0] == 0
    assert d.damping_ratio == pytest.approx(0.704, abs=1e-3)


def test_response_shape_does_not_depend_on_step_size(params):
    d = design_proportional(params.plant, 29.3)
    small, _ = predict_step(d, 0.05)
    large, _ = predict_step(d, 0.3)
    assert small.rise_time == pytest.approx(large.rise_time, rel=1e-9)
    assert small.overshoot == pytest.approx(large.overshoot, rel=1e-9)


def test_damping_falls_as_gain_grows(params):
    zetas = [design_proportional(params.plant, k).damping_ratio for k in (5, 16.2, 40)]
    assert zetas == sorted(zetas, reverse=True)


def test_complex_pairs_are_sorted_json_pairs():
    assert complex_pairs([1 - 2j, -3 + 0j, 1 + 2j]) == [[-3, 0], [1, -2], [1, 2]]
