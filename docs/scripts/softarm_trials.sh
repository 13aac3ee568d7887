#!/usr/bin/env bash
# The soft arm's first trials (docs/softarm.md): the small sweep, the image
# and actuator-space roadmaps, 40 fixed start/goal pairs past the ball of
# fixtures/scenes/circle.json, each run judged from the true tube; and the
# image roadmap's runs again seen through the rendered camera and the
# marker detector (fixtures/softarm/markers.json).
#
#   bash docs/scripts/softarm_trials.sh [PLANNER_APP] [WORK_DIR]
#
# PLANNER_APP defaults to target/release/planner-app (`cargo build
# --release -p planner-app`); WORK_DIR to a fresh temporary folder.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
app="${1:-$root/target/release/planner-app}"
work="${2:-$(mktemp -d)}"
scene="$root/fixtures/scenes/circle.json"
mkdir -p "$work" && cd "$work"
"$app" dataset collect --robot softarm --small --out ds >/dev/null
for rm in image joint; do
    "$app" roadmap build --dataset ds --metric "$rm" --out "$rm.kspr" >/dev/null 2>&1
done
for run in image joint image-rgb; do
    rm="${run%-rgb}"
    seen=()
    if [ "$run" = image-rgb ]; then
        seen=(--camera sim-rgb --detector "$root/fixtures/softarm/markers.json")
    fi
    for i in $(seq 1 40); do
        s=$(( (i * 7919) % 500 ))
        g=$(( (i * 104729 + 13) % 500 ))
        # A failed run exits non-zero; its outcome is in the JSON, and a
        # query that found no path writes none.
        "$app" run --robot softarm "${seen[@]}" --roadmap "$rm.kspr" --scene "$scene" \
            --start "$s" --goal "$g" --seed "$i" --json "run-$run-$i.json" >/dev/null 2>&1 || true
    done
done
python3 - <<'PY'
import glob, json, statistics as st
for rm in ["image", "joint", "image-rgb"]:
    runs = [json.load(open(f)) for f in glob.glob(f"run-{rm}-[0-9]*.json")]
    ok = [r for r in runs if r["success"]]
    print(
        f"{rm:9} 40 pairs: {len(runs)} planned, {len(ok)} reached the goal, "
        f"{sum(r['collided'] for r in runs)} true collisions; "
        f"median execution {st.median(r['metrics']['execution_secs'] for r in ok):.1f} s, "
        f"input motion {1000 * st.median(r['executed_input_m'] for r in ok):.0f} mm, "
        f"true final error {st.median(r['true_final_error_px'] for r in ok):.1f} px; "
        f"least clearance {1000 * min(r['min_clearance_m'] for r in runs):.0f} mm"
    )
PY
