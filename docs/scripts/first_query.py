"""First-query times on the study's own obstacle trials (the demo's
results.json): each `planner-app plan` its own process, node endpoints, as
`plan` reports the time; beside the in-process plan_secs of the study.

    python3 docs/scripts/first_query.py target/release/planner-app \
        out/demo/roadmaps data/model.pt out/demo/results.json
"""
import json, subprocess, sys, re, statistics, os
app, rmdir, model, results = sys.argv[1:5]
r = json.load(open(results))
trials = [t for t in r["trials"] if t["group"] != "obstacle_free" and t["method"] in ("image", "learned")]
scenes = set(os.path.splitext(f)[0] for f in os.listdir("fixtures/scenes"))
out = {"image": [], "learned": []}
inproc = {"image": [], "learned": []}
missing = 0
for t in trials:
    if t["scene"] not in scenes:
        missing += 1
        continue
    m = t["method"]
    args = [app, "plan", "--roadmap", f"{rmdir}/{m}.kspr", "--scene", f"fixtures/scenes/{t['scene']}.json",
            "--start", str(t["start"]), "--goal", str(t["goal"]), "--out", "/tmp/p.json"]
    if m == "learned":
        args += ["--model", model]
    p = subprocess.run(args, capture_output=True, text=True)
    x = re.search(r"([0-9.]+) ms", p.stdout)
    if x:
        out[m].append(float(x.group(1)))
        inproc[m].append(1e3 * t["plan_secs"])
for m in out:
    v = out[m]
    print(f"{m}: {len(v)} planned ({missing} trials on scenes not in fixtures/); plan's first query mean {statistics.mean(v):.3f} ms (median {statistics.median(v):.3f}, max {max(v):.3f}); the study in-process {statistics.mean(inproc[m]):.3f} ms")
