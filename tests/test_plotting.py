"""The figures (labcli.plotting), checked as images: each figure is drawn from real runs
to a PNG, read back, and the pixels of its lines and markers counted by colour; what the
image cannot say (a label's text) is read from the figure's artists."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from matplotlib import colors as mcolors

from labcli.plotting import locus_branches, plot_runs
from labcli.storage import read_run


def _run(cli, *args: str) -> Path:
    r = cli(*args, "--out", "run.h5", "--json")
    assert r.code in (0, 1), r.err
    return Path(r.json["run"])


def _image(path: Path) -> np.ndarray:
    import matplotlib.image

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return matplotlib.image.imread(path)[..., :3]


def _pixels(image: np.ndarray, colour: str, tol: float = 0.06) -> int:
    """How many pixels of ``image`` have ``colour`` (a matplotlib colour name)."""
    rgb = np.array(mcolors.to_rgb(colour))
    return int(np.all(np.abs(image - rgb) < tol, axis=-1).sum())


def _texts(fig) -> list[str]:
    return [t.get_text() for ax in fig.axes for t in ax.texts]


def _save(fig, path: Path) -> np.ndarray:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)
    return _image(path)


def test_a_step_figure_has_stepinfo_markers_both_predictions_and_the_limit(cli, tmp_path):
    run = read_run(_run(cli, "tune-pd", "--duration", "2s"))
    fig = plot_runs([run])
    texts = _texts(fig)
    m = run.metrics
    assert " 10%" in texts and " 90%" in texts
    assert f"tr = {m['rise_time']:.3g} s" in texts
    assert f"ts = {m['settling_time']:.3g} s" in texts
    assert f"Mp = {m['overshoot']:.3g} %" in texts
    assert " ±6 V" in texts  # the limit on the voltage panel
    assert any(t.startswith("the model asks for up to ") for t in texts)  # 170 V at t = 0
    x_axis = fig.axes[0]
    labels = x_axis.get_legend_handles_labels()[1]
    assert labels == [
        "reference",
        "predicted (model)",
        "predicted (±6 V)",
        "measured",
        "2 % band",
    ]
    assert x_axis.get_title() == "tune-pd: Kd = 5.62 V s/m, a = 12 1/s, p = 200 1/s (run)"
    # markers at the rise (10 % and 90 %) and at the peak, on the measured response
    markers = [line for line in x_axis.lines if line.get_marker() in ("o", "v")]
    (rise,) = [line for line in markers if line.get_marker() == "o"]
    (peak,) = [line for line in markers if line.get_marker() == "v"]
    assert peak.get_xdata()[0] == pytest.approx(m["peak_time"])
    assert peak.get_ydata()[0] == pytest.approx(m["peak"])
    t10, t90 = rise.get_xdata()
    assert t90 - t10 == pytest.approx(m["rise_time"], abs=2e-3)
    image = _save(fig, tmp_path / "step.png")
    for colour, least in (("tab:blue", 800), ("tab:orange", 400), ("tab:purple", 300)):
        assert _pixels(image, colour) > least, colour
    assert _pixels(image, "tab:red") > 100  # the ±6 V lines
    band = np.array(mcolors.to_rgb("tab:green")) * 0.12 + 0.88  # the band, at alpha 0.12
    assert np.all(np.abs(image - band) < 0.03, axis=-1).sum() > 2000


def test_an_overlay_of_two_runs_has_two_colours_each_labelled_by_its_design(cli, tmp_path):
    for k in ("16.2", "29.3"):
        r = cli("step-p", "--k", k, "--duration", "2s", "--out", f"k{k}.h5")
        assert r.code == 0, r.err
    r = cli("plot", "k16.2.h5", "k29.3.h5", "-o", "both.png")
    assert r.code == 0, r.err
    image = _image(tmp_path / "both.png")
    assert _pixels(image, "C0") > 800 and _pixels(image, "C1") > 800
    fig = plot_runs([read_run(tmp_path / f) for f in ("k16.2.h5", "k29.3.h5")])
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert labels == ["K = 16.2 V/m, 0.15 m step", "K = 29.3 V/m, 0.15 m step"]


def test_a_sweep_is_a_family_in_a_colour_map_with_a_colour_bar(cli, tmp_path):
    r = cli("step-p", "--sweep", "10:60:2", "--run-sweep", "--duration", "2s", "--out", "s.h5")
    assert r.code == 0, r.err
    run = read_run(tmp_path / "s.h5")
    fig = plot_runs([run])
    bars = [a for a in fig.axes if a.get_label() == "<colorbar>"]
    assert len(bars) == 1 and bars[0].get_ylabel() == "K [V/m]"  # the setting and its unit
    assert fig.axes[0].get_legend() is None  # no 26-entry legend
    image = _save(fig, tmp_path / "family.png")
    cmap = matplotlib.colormaps["viridis"]
    for v in (0.0, 0.5, 1.0):  # both ends and the middle of the map are drawn
        assert _pixels(image, cmap(v)[:3], tol=0.04) > 200, v


def test_the_bode_figure_has_the_model_curve_and_the_measured_points(cli, tmp_path):
    r = cli(
        "place-poles", "--ref", "sine", "--omega", "2,5", "--out", "pp.h5", "--bode", "bode.png"
    )
    assert r.code == 0, r.err
    assert "Bode figure saved to bode.png" in r.out
    image = _image(tmp_path / "bode.png")
    assert _pixels(image, "tab:orange") > 1500  # the model's gain and phase
    assert _pixels(image, "tab:blue") > 150  # the measured points
    from labcli.labs.place_poles import bode

    run = read_run(tmp_path / "pp.h5")
    fig = bode(run)
    gain_axis, phase_axis = fig.axes
    model = gain_axis.lines[0]
    points = next(line for line in gain_axis.lines if line.get_marker() == "o")
    assert model.get_xdata()[0] == pytest.approx(0.1) and model.get_xdata()[-1] == 100
    measured = run.metrics["frequency_response"]
    assert list(points.get_xdata()) == [2.0, 5.0]
    gains = [20 * np.log10(m["gain"]) for m in measured]
    assert np.allclose(points.get_ydata(), gains)
    # the measured gain lies near the model's at each frequency (a few dB)
    on_model = np.interp(np.log10([2.0, 5.0]), np.log10(model.get_xdata()), model.get_ydata())
    assert np.all(np.abs(points.get_ydata() - on_model) < 3.0)
    # the pre-lab Bode figure: the model alone
    r = cli("place-poles", "--ref", "sine", "--no-run", "--bode", "pre.png")
    assert r.code == 0
    pre = _image(tmp_path / "pre.png")
    assert _pixels(pre, "tab:orange") > 1500 and _pixels(pre, "tab:blue") < 20


def test_the_root_locus_is_drawn_over_the_range_given_with_sgrid_lines(cli, tmp_path):
    r = cli("step-p", "--search", "--k-range", "5:40:0.5", "--no-run", "--rlocus", "locus.png")
    assert r.code == 0, r.err
    image = _image(tmp_path / "locus.png")
    assert _pixels(image, "tab:blue") > 500  # the branches, drawn as lines
    assert _pixels(image, "tab:green") > 150 and _pixels(image, "tab:purple") > 150  # sgrid
    # the ends of the locus are the poles at the range's ends, not at 0
    from labcli.design import proportional_loop
    from labcli.params import load_params
    from labcli.plotting import root_locus_figure

    plant = load_params().plant
    gains = np.linspace(5.0, 40.0, 600)
    fig = root_locus_figure(proportional_loop(plant, gains).poles, gains, 0.7, 4.27, gain_name="K")
    ax = fig.axes[0]
    ends = {line.get_label(): line for line in ax.lines if line.get_label().startswith("K = ")}
    assert set(ends) == {"K = 5", "K = 40"}
    for k in (5.0, 40.0):
        want = np.sort_complex(proportional_loop(plant, k).poles[0])
        line = ends[f"K = {k:g}"]
        got = np.sort_complex(np.asarray(line.get_xdata()) + 1j * np.asarray(line.get_ydata()))
        assert np.allclose(got, want)
    branches = [line for line in ax.lines if line.get_label() == "closed-loop poles"]
    assert len(branches) == 1 and branches[0].get_linestyle() == "-"
    sgrid_lines = {line.get_label() for line in ax.lines}
    assert {"zeta = 0.7", "omega_n = 4.27 rad/s"} <= sgrid_lines
    # the light lines carry their values: four dampings and four natural frequencies
    values = {t.get_text() for t in ax.texts}
    assert {"0.2", "0.4", "0.6", "0.8"} <= values
    circles = sorted(float(t.get_text()) for t in ax.texts if t.get_position()[1] == 0.0)
    assert len(circles) == 4 and np.allclose(np.diff(circles), circles[0], rtol=0.01)


def test_locus_branches_follow_each_pole():
    # two branches that cross: sorted by value they would swap at the crossing
    k = np.linspace(-1, 1, 21)
    poles = np.stack([k, -k], axis=1).astype(complex)
    swapped = np.sort(poles.real, axis=1).astype(complex)
    branches = locus_branches(swapped)
    steps = np.abs(np.diff(branches, axis=0)).max()
    assert steps == pytest.approx(0.1)  # no jump between branches


def test_the_swingup_figure_has_a_cart_panel_with_the_track_limits_and_the_stop(
    cli, tmp_path, monkeypatch
):
    from labcli.controllers import SwingUpController

    params = tmp_path / "short-track.toml"
    r = cli("params", "copy", "ip02", str(params))
    assert r.code == 0, r.err
    text = params.read_text()
    assert "track_limit = { value = 0.37," in text
    params.write_text(
        text.replace("track_limit = { value = 0.37,", "track_limit = { value = 0.15,")
    )
    # without its planned braking the pump takes the cart past a 0.15 m limit: a real
    # run that the supervisor stops
    monkeypatch.setattr(SwingUpController, "_wall", lambda self, meas, a: a)
    path = _run(cli, "swingup", "--params", str(params), "--duration", "8s")
    run = read_run(path)
    assert run.status == "aborted" and "track" in run.reason
    fig = plot_runs([run])
    cart = next(a for a in fig.axes if a.get_ylabel() == "x [m]")
    limits = sorted(line.get_ydata()[0] for line in cart.lines if line.get_linestyle() == ":")
    assert limits == pytest.approx([-0.15, 0.15])
    assert any(t.startswith("stopped: ") and "track" in t for t in _texts(fig))
    assert " ±0.15 m track limit" in _texts(fig)
    image = _save(fig, tmp_path / "swingup.png")
    assert _pixels(image, "tab:red") > 300  # the limits and the stop marker
    assert _pixels(image, "tab:blue") > 2000


def test_the_calibration_figure_shows_the_calibrated_channel_only(cli, tmp_path):
    run = read_run(_run(cli, "calibrate-encoder", "--yes", "--trials", "2"))
    fig = plot_runs([run])
    (axis,) = fig.axes
    assert axis.get_ylabel() == "cart encoder [counts]"
    assert len(axis.lines) == 2  # one per trial, the pendulum's channel left out
    assert max(line.get_ydata().max() for line in axis.lines) > 12000


@pytest.mark.parametrize(
    "args",
    [
        ("step-p", "--no-run"),
        ("lqr", "--no-run"),
        ("observer", "--no-run"),
    ],
)
def test_the_pre_lab_figure_draws_the_prediction(cli, tmp_path, args):
    r = cli(*args, "--plot", "pre.png")
    assert r.code == 0, r.err
    image = _image(tmp_path / "pre.png")
    assert image.std() > 0.05
    coloured = sum(_pixels(image, c) for c in ("tab:orange", "tab:purple", "C0", "C3"))
    assert coloured > 300


def test_no_plotting_module_imports_a_lab():
    import ast

    import labcli.plotting

    folder = Path(labcli.plotting.__file__).parent
    modules = sorted(folder.glob("*.py"))
    assert {m.stem for m in modules} >= {"common", "time", "bode", "locus", "runs"}
    for module in modules:
        for node in ast.walk(ast.parse(module.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                # the registry is how a figure finds a lab's hooks; no lab or kit module
                assert not node.module.startswith("labcli.labs.") or node.module == (
                    "labcli.labs.registry"
                ), (module.name, node.module)


def test_a_sine_run_of_several_frequencies_is_a_panel_each_with_its_fit_and_legend(cli, tmp_path):
    r = cli("place-poles", "--ref", "sine", "--omega", "2,5", "--duration", "8s", "--out", "s.h5")
    assert r.code == 0, r.err
    fig = plot_runs([read_run(tmp_path / "s.h5")])
    panels, volts = fig.axes[:-1], fig.axes[-1]
    assert len(panels) == 2 and volts.get_ylabel() == "u [V]"
    for ax, omega in zip(panels, ("2", "5"), strict=True):
        (text,) = [t.get_text() for t in ax.texts if t.get_text().startswith("omega")]
        assert text.startswith(f"omega = {omega} rad/s") and "gain" in text and "phase" in text
        names = [t.get_text() for t in ax.get_legend().get_texts()]
        assert names[:2] == ["reference", "measured x"] and "fitted sinusoid" in names
    assert [t.get_text() for t in volts.get_legend().get_texts()] == ["2 rad/s", "5 rad/s"]
    colours = {line.get_color() for line in volts.get_lines() if line.get_linestyle() == "-"}
    assert len(colours) >= 2  # each frequency its own colour


def test_a_tune_pd_sine_figure_shows_both_predictions_and_says_which_is_which(cli, tmp_path):
    r = cli("tune-pd", "--input", "sine", "--duration", "4s", "--out", "t.h5")
    assert r.code == 0, r.err
    fig = plot_runs([read_run(tmp_path / "t.h5")])
    names = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "measured x" in names and "predicted x (model)" in names
    assert "predicted x (±6 V)" in names


def test_a_laid_out_figure_is_drawn_once_when_saved(lab_runs, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    draws = []
    draw = Figure.draw

    def counted(self, renderer):
        draws.append(renderer)
        return draw(self, renderer)

    monkeypatch.setattr(Figure, "draw", counted)
    fig = plot_runs([read_run(lab_runs[0])])  # laid out, not saved
    assert fig.get_layout_engine() is None  # else savefig draws it once more first
    draws.clear()
    fig.savefig(tmp_path / "f.png", dpi=110)
    assert len(draws) == 1


def test_a_robust_search_draws_p_against_the_gain_with_its_band(cli, tmp_path):
    """Issue 39: ``--plot`` of a robust search that ran nothing draws P(meet) of each
    candidate against Kd, one line and interval band per zero, the chosen one marked."""
    from labcli.plotting.odds import odds_figure

    r = cli(
        "tune-pd", "--search", "--zero", "12,25", "--kd-range", "3:8:1", "--design-model",
        "robust", "--scatter", "sim.actuator_gain=10%", "--robust", "30", "--plot", "odds.png",
        "--json",
    )  # fmt: skip
    assert r.code == 0, r.err
    image = _image(tmp_path / "odds.png")
    assert _pixels(image, "tab:blue") > 200 and _pixels(image, "tab:orange") > 200  # two zeros
    robust = r.json["design"]["robust"]
    fig = odds_figure(robust)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "Kd [V s/m]" and [t.get_text() for t in ax.get_legend().texts] == [
        "zero 12 1/s",
        "zero 25 1/s",
        "chosen",
    ]
    line = ax.lines[1]  # zero 25: P at each Kd, as the JSON says
    by_kd = {c["Kd"]: c["p_meet"] for c in robust["candidates"] if c["zero"] == 25.0}
    assert list(line.get_ydata()) == [by_kd[k] for k in line.get_xdata()]
