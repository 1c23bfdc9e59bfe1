"""Print a results.json as the README's Markdown tables.

    python benchmarks/criteria_table.py results.json              # worst scenario per criterion
    python benchmarks/criteria_table.py results.json --by-scenario  # every criterion x every scenario
    python benchmarks/criteria_table.py results.json --by-scenario --readme README.md --name classical

With --readme, the output replaces the text between the README's
``<!-- table:NAME -->`` and ``<!-- /table:NAME -->`` markers instead of
being printed, so the README's tables are regenerated, never typed.
"""

import contextlib
import io
import json
import sys

from rcam_bench.evaluation.output import limit_text, unit_suffix


def worst_table(d):
    w = d["summary"]["worst_by_criterion"]
    print("| criterion | worst scenario | value | limit | pass |")
    print("| --- | --- | --- | --- | --- |")
    for cid, r in w.items():
        b = next(x["bound"] for x in d["records"] if x["criterion"] == cid)
        v = "-" if r["value"] is None else f"{r['value']:.3g}"
        value = f"{v}{unit_suffix(r['unit'])}"
        print(f"| {cid} | {r['scenario']} | {value} | {'<=' if b == 'upper' else '>='} {r['limit']:g} "
              f"| {'pass' if r['passed'] else 'FAIL'} |")


def scenario_table(d):
    """Rows: criteria; columns: the scenarios flown; a cell is the value, bold when it fails."""
    scenarios = list(dict.fromkeys(r["scenario"] for r in d["records"]))
    cells, limits = {}, {}
    for r in d["records"]:
        v = "-" if r["value"] is None else f"{r['value']:.3g}"
        cells[(r["criterion"], r["scenario"])] = v if r["passed"] else f"**{v} FAIL**"
        limits[r["criterion"]] = limit_text(r)
    print("| criterion | limit | " + " | ".join(scenarios) + " |")
    print("| --- | --- | " + " | ".join("---" for _ in scenarios) + " |")
    for cid, limit in limits.items():
        print(f"| {cid} | {limit} | " + " | ".join(cells.get((cid, s), "") for s in scenarios) + " |")


def table(d, by_scenario):
    scenario_table(d) if by_scenario else worst_table(d)
    s = d["summary"]
    print(f"\n{s['criteria_passed']}/{s['criteria_total']} criteria, {s['records_passed']}/{s['records_total']} "
          f"criterion-scenario records passed; whole evaluation {d['timing']['wall_time_s']:.1f} s wall time, "
          f"rcam-bench {d.get('package_version', '?')}.")


def main(argv):
    with open(argv[1]) as f:
        d = json.load(f)
    by_scenario = "--by-scenario" in argv
    if "--readme" not in argv:
        table(d, by_scenario)
        return
    readme, name = argv[argv.index("--readme") + 1], argv[argv.index("--name") + 1]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        table(d, by_scenario)
    with open(readme) as f:
        text = f.read()
    start, end = f"<!-- table:{name} -->", f"<!-- /table:{name} -->"
    if start not in text or end not in text:
        sys.exit(f"{readme}: markers {start} and {end} not found; add them where the table goes")
    head, rest = text.split(start, 1)
    _old, tail = rest.split(end, 1)
    with open(readme, "w") as f:
        f.write(head + start + "\n" + out.getvalue() + end + tail)


if __name__ == "__main__":
    main(sys.argv)
