"""Bad input: one clear message naming the file and element (and line), non-zero exit,
nothing written."""
from __future__ import annotations

import json

import pytest

from stringfold.planner import PatternError, load_pattern
from stringfold.planner.cli import main

SQUARE_FOLD = {
    "file_spec": 1.2, "frame_unit": "mm",
    "vertices_coords": [[0, 0], [100, 0], [100, 100], [0, 100]],
    "edges_vertices": [[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]],
    "edges_assignment": ["B", "B", "B", "B", "V"],
}


def text_file(path, text):
    path.write_text(text)
    return path


def fold_file(tmp_path, **changes):
    doc = dict(SQUARE_FOLD, **changes)
    path = tmp_path / "p.fold"
    path.write_text(json.dumps(doc, indent=1, allow_nan=True))
    return path


CASES = {
    "malformed XML": (lambda w, t: w('<line x1="0" y1="0" x2="1" y2="1" stroke="red">'),
                      r"p\.svg:\d+: malformed XML"),
    "malformed JSON": (lambda w, t: text_file(t / "p.fold", '{"vertices_coords": [[0, 0],\n [1, 1]\n'),
                       r"p\.fold:3: malformed JSON"),
    "empty SVG": (lambda w, t: text_file(t / "e.svg", ""), r"e\.svg: the file is empty"),
    "empty FOLD": (lambda w, t: text_file(t / "e.fold", "  \n"), r"e\.fold: the file is empty"),
    "NaN in SVG": (lambda w, t: w('<line x1="nan" y1="0" x2="50" y2="50" stroke="red"/>'),
                   r"p\.svg:3: <line>: coordinates are not finite"),
    "infinity in a path": (lambda w, t: w('<path id="bad" d="M 0 0 L 1e999 5" stroke="red"/>'),
                           r"p\.svg:3: <path id='bad'>: coordinates are not finite"),
    "NaN in FOLD": (lambda w, t: fold_file(t, vertices_coords=[[0, 0], [100, 0], [100, float("nan")], [0, 100]]),
                    r"p\.fold:\d+: vertices_coords\[2\]: coordinates are not finite"),
    "crease outside the sheet": (lambda w, t: w('<line id="far" x1="50" y1="50" x2="150" y2="50" stroke="red"/>'),
                                 r"<line id='far'>: crease lies outside the sheet"),
    "overlapping collinear creases": (
        lambda w, t: w('<line id="a" x1="0" y1="50" x2="70" y2="50" stroke="red"/>'
                       '<line id="b" x1="30" y1="50" x2="100" y2="50" stroke="blue"/>'),
        r"<line id='a'>.*<line id='b'>: overlapping collinear creases"),
    "FOLD edge with an unknown vertex": (
        lambda w, t: fold_file(t, edges_vertices=[[0, 1], [1, 2], [2, 3], [3, 0], [0, 7]]),
        r"p\.fold:\d+: edges_vertices\[4\]: edge refers to vertex 7, but there are 4 vertices"),
    "no sheet boundary": (lambda w, t: w('<line x1="0" y1="0" x2="100" y2="100" stroke="red"/>', square=False),
                          r"p\.svg: no sheet boundary"),
    "open boundary": (lambda w, t: w('<polyline points="0,0 100,0 100,100" stroke="black" fill="none"/>',
                                     square=False),
                      r"sheet boundary is not closed"),
    "not an SVG": (lambda w, t: text_file(t / "x.svg", "<html><body/></html>"),
                   r"not an SVG file"),
    "unknown FOLD assignment": (lambda w, t: fold_file(t, edges_assignment=["B", "B", "B", "B", "Q"]),
                                r"edges_assignment\[4\]: unknown assignment 'Q'"),
    "malformed path data": (lambda w, t: w('<path id="p" d="M 0 0 L 10 oops" stroke="red"/>'),
                            r"<path id='p'>: malformed geometry"),
}


#: Refused only with --strict (otherwise read with a warning: tests/test_import_leniency.py).
STRICT_CASES = {
    "zero-length SVG element": (lambda w, t: w('<line id="z" x1="10" y1="10" x2="10" y2="10" stroke="blue"/>'),
                                r"p\.svg:3: <line id='z'>: zero-length element"),
    "moveto-only SVG path": (lambda w, t: w('<path id="m" d="M 10,10" stroke="red"/>'),
                             r"p\.svg:3: <path id='m'>: the element draws nothing"),
    "zero-length FOLD edge": (lambda w, t: fold_file(t, edges_vertices=[[0, 1], [1, 2], [2, 3], [3, 0], [2, 2]]),
                              r"edges_vertices\[4\]: the element draws nothing"),
    "no boundary": (lambda w, t: w('<polygon points="0,0 100,0 100,100 0,100" stroke="red"/>', square=False),
                    r"p\.svg: no sheet boundary \(--strict\)"),
}


@pytest.mark.parametrize("case", sorted(STRICT_CASES))
def test_strict_refuses_what_is_otherwise_a_warning(case, write_svg, tmp_path, capsys):
    make, pattern = STRICT_CASES[case]
    path = make(write_svg, tmp_path)
    with pytest.raises(PatternError, match=pattern):
        load_pattern(path, strict=True)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert main(["mesh", str(path), "--strict", "-o", str(out_dir / "m.ply")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error:" in err and str(path) in err
    assert list(out_dir.iterdir()) == []
    assert load_pattern(path).warnings  # lenient: read, with a warning


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_message(case, write_svg, tmp_path):
    make, pattern = CASES[case]
    path = make(write_svg, tmp_path)
    with pytest.raises(PatternError, match=pattern) as info:
        load_pattern(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_cli_exits_nonzero_and_writes_nothing(case, write_svg, tmp_path, capsys):
    make, pattern = CASES[case]
    path = make(write_svg, tmp_path)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    code = main(["mesh", str(path), "-o", str(out_dir / "m.ply")])
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error:" in err and str(path) in err
    assert list(out_dir.iterdir()) == []
    assert main(["inspect", "--json", str(path)]) == 2


def test_line_numbers_in_fold_messages(tmp_path):
    path = fold_file(tmp_path, edges_vertices=[[0, 1], [1, 2], [2, 3], [3, 0], [0, 9]])
    text = path.read_text().splitlines()
    with pytest.raises(PatternError) as info:
        load_pattern(path)
    line = int(str(info.value).split(":")[1])
    # The message points at the offending edge [0, 9]: its item starts on that line.
    item = " ".join(text[line - 1 : line + 3])
    assert item.split("]")[0].replace(" ", "") == "[0,9"


def test_identical_duplicates_are_merged_with_a_warning(write_svg):
    p = load_pattern(write_svg('<line x1="0" y1="50" x2="100" y2="50" stroke="red"/>' * 2))
    assert p.counts_by_assignment() == {"M": 1, "B": 4}
    assert any("drawn twice" in w for w in p.warnings)


def test_width_and_scale_exclusive(write_svg):
    with pytest.raises(PatternError, match="either --width or --scale"):
        load_pattern(write_svg(""), width=10, scale=2)
