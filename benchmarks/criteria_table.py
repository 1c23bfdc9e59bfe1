"""Print a results.json as the Markdown table of the README: python benchmarks/criteria_table.py results.json"""

import json, sys
d = json.load(open(sys.argv[1]))
w = d["summary"]["worst_by_criterion"]
print("| criterion | worst scenario | value | limit | pass |")
print("| --- | --- | --- | --- | --- |")
for cid, r in w.items():
    b = next(x["bound"] for x in d["records"] if x["criterion"] == cid)
    v = "-" if r["value"] is None else f"{r['value']:.3g}"
    print(f"| {cid} | {r['scenario']} | {v} {r['unit']} | {'<=' if b == 'upper' else '>='} {r['limit']:g} | {'pass' if r['passed'] else 'FAIL'} |")
s = d["summary"]
print(f"\n{s['criteria_passed']}/{s['criteria_total']} criteria, {s['records_passed']}/{s['records_total']} criterion-scenario records passed; whole evaluation {d['timing']['wall_time_s']:.1f} s wall time.")
