"""The README's figures come from files (legible/readme_figures.py): every marked table and
figure is what the committed files give, and a figure that drifts from its file is caught."""

from legible.readme_figures import FIGURE, README, TABLE, differences, rendered


def test_every_marked_figure_and_table_is_what_its_file_says():
    text = README.read_text()
    assert len(TABLE.findall(text)) >= 2 and len(FIGURE.findall(text)) >= 6
    assert differences(text) == [], "run `python -m legible.readme_figures` and commit"


def test_a_figure_typed_by_hand_is_caught():
    """What happened before the figures were read from files: the README said 2.29 M
    steps while the run's state.json said 2,275,120."""
    text = README.read_text()
    figure = FIGURE.search(text)
    drifted = text.replace(figure.group(0), f"9{figure.group(0)}", 1)
    assert differences(drifted) == [f"figure {figure.group(2)}: README "
                                    f"{'9' + figure.group(1)!r}, files {figure.group(1)!r}"]
    table = TABLE.search(text)
    cell = table.group(3).splitlines()[2]
    edited = text.replace(cell, cell.replace("|", "| 0", 1), 1)
    assert differences(edited) == [f"table {table.group(2)}: the README's differs from its "
                                   "files"]
    assert rendered(edited) == rendered(text) == text  # rewriting restores the files' figures
