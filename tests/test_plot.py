"""ikbench.plot's own parts: the PNG writer, the ticks, the log axes' labels."""

import io

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.ticker import MaxNLocator
from PIL import Image

from ikbench.plot import _figure, _log_scale, png, power_of_ten, save_figure


def test_png_writes_the_pixels_pillow_reads_back():
    """Pillow, an independent decoder, reads our PNG as the image given: smooth rows, noise, edge values."""
    rng = np.random.default_rng(0)
    ramp = np.broadcast_to(np.arange(256, dtype=np.uint8)[None, :, None], (3, 256, 4))
    for image in (rng.integers(0, 256, (37, 53, 4), dtype=np.uint8), np.full((1, 1, 4), 255, np.uint8), ramp):
        decoded = Image.open(io.BytesIO(png(image)))
        assert decoded.mode == "RGBA" and decoded.size == (image.shape[1], image.shape[0])
        assert np.array_equal(np.asarray(decoded), image)
        assert "matplotlib" in decoded.info["Software"]
    with pytest.raises(ValueError, match="uint8"):
        png(np.zeros((4, 4, 3), np.uint8))


def test_a_figure_is_saved_at_the_dpi_asked_and_keeps_its_own(tmp_path):
    fig, ax = _figure(1, 1, (4, 3), {})
    ax.plot([0, 1], [0, 1])
    own = fig.dpi
    assert Image.open(save_figure(fig, tmp_path / "a.png", dpi=50)).size == (200, 150)
    assert fig.dpi == own
    assert Image.open(save_figure(fig, tmp_path / "b.png")).size == (round(4 * own), round(3 * own))


def test_ticks_are_made_only_inside_the_view_with_the_labels_a_plain_locator_gives():
    fig, ax = _figure(1, 1, (4, 3), {})
    ax.plot([0.13, 7.9], [1e-3, 42.0])
    _log_scale(ax)
    FigureCanvasAgg(fig).draw()
    for axis in (ax.xaxis, ax.yaxis):
        lo, hi = sorted(axis.get_view_interval())
        locs = axis.get_majorticklocs()
        assert len(locs) >= 3 and all(lo <= x <= hi for x in locs)
        assert len(axis.majorTicks) == len(locs)  # no tick made for a location out of view
    plain = MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]).tick_values(*ax.get_xlim())
    assert list(ax.xaxis.get_majorticklocs()) == [x for x in plain if ax.get_xlim()[0] <= x <= ax.get_xlim()[1]]


def test_log_axis_labels_are_powers_of_ten_in_plain_text():
    assert [power_of_ten(v) for v in (1e-3, 1.0, 100.0, 1e12)] == ["10⁻³", "10⁰", "10²", "10¹²"]
    assert power_of_ten(2.0) == "2" and power_of_ten(0.0) == "" and power_of_ten(float("inf")) == ""
