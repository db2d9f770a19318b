#!/bin/bash
# RFC success and planning time on random real problems of 50/100/200-module VGT and
# 3-RPS arms (issue 26's scale study): per arm, PROBLEMS scenarios with target
# `{ random_problem = SEED }` (SEED 1..PROBLEMS; the end-frame of a random collision-free
# configuration), obstacle-free (the paper's crosses are placed for the 20-module case
# space), the default planner settings, every plan audited by the exact checker. Success
# is the scenario's status `exact` (every precision frame within epsilon) and every change
# collision-free by the exact checker. Time is the plan's own wall time on one thread
# (model loading and the audit excluded).
# Usage: benches/planner_scale.sh [DAHM_BINARY] [PROBLEMS] (defaults target/release/dahm,
# 20); writes planner_scale.tsv (one row per problem) in the current folder and prints a
# summary per arm.
set -euo pipefail
D=$(realpath "${1:-target/release/dahm}")
problems=${2:-20}
work=$(mktemp -d)
out=planner_scale.tsv
echo -e "arm\tmodules\tseed\tstatus\texact_collision_free\terror1\tseconds" > "$out"
for k in vgt rps; do
  for n in 50 100 200; do
    "$D" model generate "$k" --modules "$n" -o "$work/$k$n.urdf" > /dev/null 2>&1
    files=()
    for s in $(seq 1 "$problems"); do
      f="$work/${k}${n}_$s.toml"
      printf 'name = "%s%s_%s"\nmodel = "%s%s.urdf"\ntarget = { random_problem = %s }\n[obstacles]\nkind = "none"\n[outputs]\nrecording = false\nplots = false\n' \
        "$k" "$n" "$s" "$k" "$n" "$s" > "$f"
      files+=("$f")
    done
    "$D" run "${files[@]}" --out "$work/out" --no-record > /dev/null 2>&1 || true
    for s in $(seq 1 "$problems"); do
      j="$work/out/${k}${n}_$s.json"
      if [ -f "$j" ]; then
        python3 -c "import json,sys; p=json.load(open(sys.argv[1]))['plans'][0]; print('\t'.join(map(str,[p['status'], p['exact_collision_free'], p['error1'], p['seconds']])))" "$j" \
          | sed "s/^/$k\t$n\t$s\t/" >> "$out"
      else
        echo -e "$k\t$n\t$s\tfailed\t-\t-\t-" >> "$out"
      fi
    done
  done
done
rm -rf "$work"
python3 - "$out" <<'EOF'
import csv, statistics, sys
rows = list(csv.DictReader(open(sys.argv[1]), delimiter="\t"))
print("| arm | modules | problems | success | median s | mean s | mean error I |")
print("|---|---|---|---|---|---|---|")
for arm in ("vgt", "rps"):
    for n in ("50", "100", "200"):
        r = [x for x in rows if x["arm"] == arm and x["modules"] == n and x["status"] != "failed"]
        if not r:
            continue
        ok = sum(x["status"] == "exact" and x["exact_collision_free"] != "False" for x in r)
        t = [float(x["seconds"]) for x in r]
        e = [float(x["error1"]) for x in r]
        print(f"| {arm} | {n} | {len(r)} | {100 * ok / len(r):.0f} % | {statistics.median(t):.3f} | {statistics.mean(t):.3f} | {statistics.mean(e):.5f} |")
EOF
