"""The report's figures: one colour per method, one dash per setting of it, compact
update counts."""

from __future__ import annotations

from hissd.experiments.plots import compact_updates, line_styles, pyplot


def test_settings_of_one_method_share_its_colour_and_differ_in_dash():
    styles = line_styles(["bc (updates=20000)", "bc (updates=200000)", "iql", "td3-bc"])
    assert styles["bc (updates=20000)"][0] == styles["bc (updates=200000)"][0] == "C0"
    assert styles["bc (updates=20000)"][1] != styles["bc (updates=200000)"][1]
    assert styles["iql"] == ("C1", "-") and styles["td3-bc"] == ("C2", "-")


def test_update_counts_are_written_compactly():
    plt = pyplot()
    fig, ax = plt.subplots()
    ax.plot([0, 100_000, 200_000], [0, 1, 2])
    compact_updates(ax)
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
    plt.close(fig)
    assert "100k" in labels and "200k" in labels, labels
