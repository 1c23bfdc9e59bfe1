"""The criteria loader: the default set, and every way a file can be wrong."""

from __future__ import annotations

import pytest

from rcam_bench.evaluation.criteria import CriteriaError, load_criteria, parse_criteria

GOOD = '''schema = "rcam-bench-criteria/1"
evaluation = "rcam-bench-v2"

[[criterion]]
id = "a"
description = "max |e_lat|"
metric = "max_abs"
signal = "e_lat"
scenarios = ["deterministic"]
limit = 10.0
unit = "m"
provenance = "test"
'''


def test_default_set_loads():
    crit = load_criteria()
    assert len(crit.criteria) == 63
    assert len(crit.sha256) == 64
    ids = [c.id for c in crit.criteria]
    assert len(ids) == len(set(ids))
    lat = next(c for c in crit.criteria if c.id == "track.e_lat.straight")
    assert lat.scenarios == ("nominal", "crosswind", "engine-failure", "windshear", "corners")
    assert lat.segments == ("L1", "L2", "D1", "G1") and lat.window == "before-failure" and lat.line > 0
    assert all(c.provenance for c in crit.criteria)


def test_margins_and_units():
    c = parse_criteria(GOOD).criteria[0]
    assert c.margin(7.5) == pytest.approx(0.25) and c.passed(10.0) and not c.passed(10.01)
    low = parse_criteria(GOOD.replace('limit = 10.0', 'limit = 1.23\nbound = "lower"')).criteria[0]
    assert low.margin(1.5) == pytest.approx((1.5 - 1.23) / 1.23) and not low.passed(1.2)
    bank = GOOD.replace('unit = "m"', 'unit = "deg"').replace('signal = "e_lat"', 'signal = "phi"')
    deg = parse_criteria(bank).criteria[0]
    assert deg.to_unit(0.5235987755982988) == pytest.approx(30.0)


def test_user_file_from_disk(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(GOOD)
    crit = load_criteria(path)
    assert crit.criteria[0].id == "a" and "mine.toml" in crit.source


def test_a_file_saved_with_a_byte_order_mark_reads_as_without(tmp_path):
    plain, marked = tmp_path / "plain.toml", tmp_path / "marked.toml"
    plain.write_text(GOOD, encoding="utf-8")
    marked.write_text(GOOD, encoding="utf-8-sig")  # as Windows editors save "UTF-8 with BOM"
    assert marked.read_bytes().startswith(b"\xef\xbb\xbf")
    a, b = load_criteria(plain), load_criteria(marked)
    assert a.criteria == b.criteria and a.sha256 == b.sha256
    # The mark only at the start: a line's numbers stay those an editor shows.
    marked.write_text(GOOD.replace('metric = "max_abs"', 'metric = "maxabs"'), encoding="utf-8-sig")
    with pytest.raises(CriteriaError, match=r"marked.toml', line 7 \(criterion 'a'\): unknown metric 'maxabs'"):
        load_criteria(marked)


@pytest.mark.parametrize("change, message", [
    (("metric = \"max_abs\"", "metric = \"maxabs\""), r"x.toml', line 7 \(criterion 'a'\): unknown metric 'maxabs'; did you mean 'max_abs'\?"),
    (("signal = \"e_lat\"", "signal = \"elat\""), r"unknown signal 'elat'; did you mean 'e_lat'\?"),
    (("[\"deterministic\"]", "[\"nominall\"]"), r"unknown scenario 'nominall'; did you mean 'nominal'\?"),
    (("limit = 10.0", "limit = 10.0\nsegments = [\"G2\"]"), r"unknown segment 'G2'"),
    (("limit = 10.0", "limit = \"ten\""), r"limit must be a finite number, received 'ten'"),
    (("limit = 10.0", "limit = 10.0\nwindow = \"later\""), r"unknown window 'later'"),
    (("limit = 10.0", "limit = 10.0\nbound = \"above\""), r"bound must be 'upper' or 'lower'"),
    (("limit = 10.0", "limit = 10.0\ncolour = \"red\""), r"unknown key\(s\) \['colour'\]"),
    (("unit = \"m\"\n", ""), r"missing key\(s\) \['unit'\]"),
    (("unit = \"m\"", "unit = \"furlong\""), r"unknown unit 'furlong'"),
    (("schema = \"rcam-bench-criteria/1\"", "schema = \"other/9\""), r"line 1: schema must be 'rcam-bench-criteria/1'"),
    (("metric = \"max_abs\"", "metric = \"rise_time\""), r"metric 'rise_time' applies to the manoeuvres only"),
    (("description = \"max |e_lat|\"", "description = \"\""), r"description must be a non-empty string"),
    (("scenarios = [\"deterministic\"]", "scenarios = []"), r"scenarios must be a non-empty list"),
    # A unit that does not measure the signal (a length in deg had been scored as 57.3 "deg" a metre).
    (("unit = \"m\"", "unit = \"deg\""), r"x.toml', line \d+ \(criterion 'a'\): unit 'deg' cannot measure signal "
                                        r"'e_lat' \(SI unit m\); give 'm'$"),
    (("unit = \"m\"", "unit = \"g\""), r"unit 'g' cannot measure signal 'e_lat' \(SI unit m\); give 'm'$"),
    (("metric = \"max_abs\"", "metric = \"fraction\""), r"unit 'm' cannot measure metric 'fraction'; give '%' or '-'$"),

])
def test_every_rejection_names_the_line_and_the_reason(change, message):
    old, new = change
    text = GOOD.replace(old, new)
    assert text != GOOD
    with pytest.raises(CriteriaError, match=message):
        parse_criteria(text, "criteria file 'x.toml'")


def test_syntax_error_and_duplicates():
    with pytest.raises(CriteriaError, match=r"not valid TOML: Invalid value \(at line 7, column 10\)"):
        parse_criteria(GOOD.replace('metric = "max_abs"', 'metric = max_abs'))
    with pytest.raises(CriteriaError, match=r"line 14 \(criterion 'a'\): duplicate criterion id 'a' \(first at line 4\)"):
        parse_criteria(GOOD + "\n" + GOOD[GOOD.index("[[criterion]]"):])
    with pytest.raises(CriteriaError, match="no \\[\\[criterion\\]\\] tables"):
        parse_criteria('schema = "rcam-bench-criteria/1"\n')
    with pytest.raises(CriteriaError, match="criteria file 'nope.toml' not found"):
        load_criteria("nope.toml")


def test_the_refly_command_names_the_criteria_file_as_given(tmp_path):
    """The re-fly command of a Monte-Carlo aircraft had read the criteria path back out of the source's words,
    a repr shortened past 300 characters: a file whose name holds a quote, or a long path, was left out or cut."""
    import shlex

    from rcam_bench.evaluation.criteria import default_criteria_text
    from rcam_bench.evaluation.output import refly_command

    folder = tmp_path / ("d" * 150) / ("e" * 150)
    folder.mkdir(parents=True)
    path = folder / "it's mine.toml"
    path.write_text(default_criteria_text()[0])
    crit = load_criteria(path)
    assert crit.path == str(path) and load_criteria().path is None
    data = {"controller": {"spec": "ctl.py", "params": {}}, "seeds": {"monte_carlo_n": 300, "monte_carlo": 0},
            "criteria": {"source": crit.source, "path": crit.path}}
    words = shlex.split(refly_command(data, 7))
    assert words[words.index("--criteria") + 1] == str(path)
    data["criteria"] = {"source": load_criteria().source, "path": None}
    assert "--criteria" not in shlex.split(refly_command(data, 7))
