"""Figures without pyplot: the title placement option of ``new_figure``, against matplotlib's own."""

import io

import numpy as np

from flatrack.apps.plotting import DPI, PANEL_ROW_MARGINS, new_figure


def _pixels(fig) -> np.ndarray:
    from matplotlib.image import imread

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    buf.seek(0)
    return imread(buf)


def _log_panels(titles_at_top: bool):
    fig, axes = new_figure((8, 3), 1, 2, margins=PANEL_ROW_MARGINS, titles_at_top=titles_at_top, squeeze=False)
    t = np.linspace(0.0, 10.0, 200)
    for k, ax in enumerate(axes[0]):
        ax.semilogy(t, 1e-6 + np.exp(-(k + 1) * t), label="|e|")
        ax.set_title(f"panel {k}: a title as wide as the report's", fontsize=9)
        ax.set_xlabel("t [s]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    return fig


def test_titles_at_top_are_where_matplotlib_puts_them_on_log_panels():
    # Log axes have no offset text and these panels no top ticks: matplotlib's automatic placement
    # leaves the titles at the top, so the fixed placement draws the same pixels.
    assert np.array_equal(_pixels(_log_panels(True)), _pixels(_log_panels(False)))


def test_the_default_still_lifts_a_title_above_a_y_offset_text():
    # A linear axis of values near 1e-6 shows an offset text ("1e-6") at its top left; a wide title
    # there is lifted above it by the automatic placement, which is why it stays the default.
    def draw(titles_at_top):
        fig, ax = new_figure((4, 3), margins={"left": 0.2, "right": 0.95, "bottom": 0.15, "top": 0.8},
                             titles_at_top=titles_at_top)
        ax.plot([0.0, 1.0], [1e-6, 3e-6])
        ax.set_title("a title wide enough to reach the offset text of the y axis", fontsize=9)
        fig.savefig(io.BytesIO(), format="png")   # at the figure's dpi, where the extents below are measured
        assert ax.yaxis.offsetText.get_text() == "1e\u22126"
        return (ax.title.get_position()[1], ax.title.get_window_extent().y0,
                ax.yaxis.offsetText.get_window_extent().y1)

    auto_y, auto_bottom, offset_top = draw(False)
    fixed_y, fixed_bottom, _ = draw(True)
    assert fixed_y == 1.0 < auto_y
    assert fixed_bottom < offset_top <= auto_bottom + 1e-9
