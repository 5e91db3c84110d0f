"""The pictures of ``run --plot`` and ``plot-friction`` (cosim/figures.py) on synthetic recordings.

Expected behaviour (issue: first contact, the pictures): the "ABS active" shading has a legend entry; a
controller without the gray predictor (its ``slip_predicted`` is the measured slip it used, one row late
with Jacobi) gets no "gray prediction" entry; a gray prediction is drawn under the slip and inside the
slip axis; a torque that switches between 0 and full every step is drawn as a moving mean with a min-max
band plus a zoom of its samples; the file's suffix chooses the format (checked by the files' magic bytes);
in plot-friction the peaks' legend entry is the circle that is drawn. The recordings are built here, so
every expected number follows from their construction.
"""
import numpy as np
import pytest

from cosim.figures import (PICTURE_FORMATS, friction_figure, moving_window, picture_format, plot_friction,
                           plot_run)

FIELDS = ("time", "plant.slip", "plant.slip_measured", "reference.slip_ref", "controller.slip_predicted",
          "controller.brake_torque", "controller.abs_active", "plant.vehicle_speed", "plant.wheel_speed",
          "plant.distance")
MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF-", "svg": b"<?xml", "eps": b"%!PS-Adobe", "jpg": b"\xff\xd8\xff"}


def recording(gray: bool, rows: int = 1000, dt: float = 1e-3):
    """A 1 s stop: ABS active for the first 0.8 s with the torque switching 0 / 9 N·m every step; the measured
    slip is the slip plus +-0.01; a gray controller forecasts the slip +-0.3 off, a plain one reports the
    measured slip one row late (as under Jacobi)."""
    data = np.zeros(rows, dtype=[(n, bool if n == "controller.abs_active" else float) for n in FIELDS])
    k = np.arange(rows)
    data["time"] = k * dt
    data["plant.slip"] = 0.2
    data["plant.slip_measured"] = 0.2 + 0.01 * (-1.0) ** k
    data["reference.slip_ref"] = 0.2
    data["controller.abs_active"] = k < 0.8 * rows
    data["controller.brake_torque"] = np.where(data["controller.abs_active"], 9.0 * (k % 2), 9.0)
    if gray:
        data["controller.slip_predicted"] = 0.2 + 0.3 * (-1.0) ** k
    else:
        data["controller.slip_predicted"][1:] = data["plant.slip_measured"][:-1]
    data["plant.vehicle_speed"] = np.linspace(19.4, 0.0, rows)
    data["plant.wheel_speed"] = 0.8 * data["plant.vehicle_speed"]
    data["plant.distance"] = np.linspace(0.0, 14.0, rows)
    return data


def legend_texts(fig):
    return {t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()}


def test_the_abs_shading_has_a_legend_entry_and_a_pid_run_no_gray_prediction(tmp_path):
    texts = legend_texts(plot_run(recording(gray=False), tmp_path / "pid.png"))
    assert "ABS active" in texts
    assert not [t for t in texts if "gray prediction" in t]


def test_a_gray_prediction_is_drawn_under_the_slip_and_inside_the_axis(tmp_path):
    fig = plot_run(recording(gray=True), tmp_path / "gray.png")
    slip_ax = fig.axes[0]
    lines = {line.get_label(): line for line in slip_ax.get_lines()}
    prediction = lines["gray prediction $\\lambda_p$"]
    assert prediction.get_zorder() < lines["slip $\\lambda$"].get_zorder()
    low, high = slip_ax.get_ylim()
    assert low < -0.1 and high > 0.5       # the forecast spans 0.2 +- 0.3: -0.1 .. 0.5, all of it visible


def test_a_chattering_torque_is_a_moving_mean_a_band_and_a_zoom_of_the_samples(tmp_path):
    fig = plot_run(recording(gray=False), tmp_path / "pid.png")
    texts = legend_texts(fig)
    assert "brake torque command: mean over 20 ms" in texts
    assert "brake torque command: min-max over 20 ms" in texts
    zoom = next(ax for ax in fig.axes if ax.get_title().startswith("zoom"))
    samples = zoom.get_lines()[0].get_ydata()
    # the zoom's 0.1 s in the middle of the ABS phase hold about 100 samples of 0 and 9 N·m each
    assert 95 <= len(samples) <= 102 and set(np.unique(samples)) == {0.0, 9.0}


def test_the_moving_window_of_a_switching_signal():
    # 0, 9, 0, 9, ...: every centred window of 21 samples holds 10 or 11 nines
    mean, low, high = moving_window(9.0 * (np.arange(200) % 2), 21)
    inner = slice(10, -10)
    assert np.all(low[inner] == 0.0) and np.all(high[inner] == 9.0)
    assert np.all(np.abs(mean[inner] - 4.5) <= 9.0 / 21 / 2 + 1e-12)


@pytest.mark.parametrize("fmt", sorted(MAGIC))
def test_the_suffix_chooses_the_format(tmp_path, fmt):
    run = tmp_path / f"run.{fmt}"
    plot_run(recording(gray=True, rows=300), run)
    assert run.read_bytes().startswith(MAGIC[fmt]), run.read_bytes()[:12]


def test_plot_friction_writes_the_format_of_the_suffix(tmp_path):
    path = tmp_path / "friction.PDF"
    plot_friction(path)
    assert path.read_bytes().startswith(MAGIC["pdf"])


def test_an_unknown_suffix_is_refused_naming_the_formats(tmp_path):
    with pytest.raises(ValueError, match=r"suffix \.xyz names no picture format; use one of \.png, \.pdf"):
        plot_run(recording(gray=False), tmp_path / "run.xyz")
    assert not (tmp_path / "run.xyz").exists()
    assert picture_format("a/b.SVG") == "svg" and "pdf" in PICTURE_FORMATS


def test_plot_friction_shows_the_peaks_as_the_circles_drawn():
    fig, rows = friction_figure()
    legend = fig.axes[1].get_legend()
    entry = next(h for h, text in zip(legend.legend_handles, legend.get_texts()) if text.get_text().startswith("peaks"))
    assert entry.get_marker() == "o" and entry.get_linestyle() == "--"
    # and the panel draws a circle at every LuGre peak
    drawn = {(round(x, 6), round(y, 6)) for line in fig.axes[1].get_lines() if line.get_marker() == "o"
             for x, y in zip(line.get_xdata(), line.get_ydata())}
    assert {(round(r.slip, 6), round(r.mu, 6)) for r in rows[1:]} <= drawn
