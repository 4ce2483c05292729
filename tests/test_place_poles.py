"""Lab 6a on the model and on the virtual rig with its default realism."""

import pytest

from labcli.experiment import RunOptions
from labcli.labs.place_poles import run_place_poles
from labcli.storage import read_run


def test_design_matches_the_lab_book(params):
    r = run_place_poles(RunOptions(params=params, no_run=True))
    assert r.design["K"] == pytest.approx([-12.9796, -14.7230, -47.8456, -6.5363], abs=0.002)
    assert sorted(p[0] for p in r.design["open_loop_poles"]) == pytest.approx(
        [-7.5515, -4.1290, 0.0, 4.8682], abs=1e-4
    )
    assert r.design["ctrb_rank"] == 4


@pytest.mark.parametrize("velocity", ["derivative", "observer"])
def test_balances_for_the_whole_run(params, velocity):
    r = run_place_poles(RunOptions(params=params, no_save=True), velocity=velocity)
    assert r.status == "complete" and r.reason is None
    assert r.measured["balanced_time"] == pytest.approx(10.0)
    assert r.measured["theta_max"] < 0.1


def test_survives_pushes(params):
    r = run_place_poles(RunOptions(params=params, no_save=True), push=[3.0, 6.0])
    assert r.status == "complete" and r.measured["theta_max"] > 0.05


def test_sine_runs_are_saved_and_analysed_beside_the_model(params, tmp_path):
    path = tmp_path / "sine.h5"
    r = run_place_poles(RunOptions(params=params, out=path), ref="sine", omegas=[1.0, 2.0, 5.0])
    assert r.status == "complete"
    pred = r.predicted["frequency_response"]
    meas = r.measured["frequency_response"]
    assert [p["omega"] for p in pred] == [1.0, 2.0, 5.0] == [m["omega"] for m in meas]
    for p, m in zip(pred, meas, strict=True):
        assert m["gain"] == pytest.approx(p["gain"], rel=0.25)
        assert m["phase_deg"] == pytest.approx(p["phase_deg"], abs=15)
        assert m["phase_deg"] < 0 and m["periods"] >= 3 and m["residual"] < 0.1
    run = read_run(path)
    assert [s.attrs["settings"]["omega"] for s in run.runs] == [1.0, 2.0, 5.0]
    assert all(s.status == "complete" for s in run.runs)


def test_a_sine_run_that_saturates_is_left_out_of_the_comparison(cli):
    r = cli("place-poles", "--ref", "sine", "--omega", "2,10", "--amp", "0.2m", "--no-save")
    assert r.code == 0
    assert "omega = 10 rad/s: left out of the comparison with the model: " in " ".join(
        r.out.split()
    )
    j = cli("place-poles", "--ref", "sine", "--omega", "2,10", "--amp", "0.2m", "--no-save",
            "--json").json["measured"]["frequency_response"]  # fmt: skip
    low, high = j
    assert low["excluded"] is None and low["saturated_share"] <= 0.01
    assert high["saturated_share"] > 0.1
    assert (
        high["excluded"]
        == f"{100 * high['saturated_share']:.0f} % of the fit's ticks at the 6 V limit"
    )


def test_poles_that_start_with_a_minus_need_no_equals_sign(cli):
    """Issue 41 point 6: ``--poles -1.9+10j,...`` as the README writes it now."""
    spaced = cli(
        "place-poles", "--poles", "-1.9+10j,-1.9-10j,-1.6+3j,-1.6-3j", "--no-run", "--json"
    )
    equals = cli("place-poles", "--poles=-1.9+10j,-1.9-10j,-1.6+3j,-1.6-3j", "--no-run", "--json")
    assert spaced.code == equals.code == 0, spaced.err
    assert spaced.json["design"]["K"] == equals.json["design"]["K"]
