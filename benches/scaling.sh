#!/bin/bash
# Time and peak memory of `fk`, `check collision` (100 changes) and `plan` (among the
# crosses and obstacle-free) for 20/50/100/200-module 3-RPS and VGT arms, one process per
# run under /usr/bin/time (wall s, peak MB). Usage: benches/scaling.sh [DAHM_BINARY]
# (default target/release/dahm); writes scaling.tsv in the current folder.
set -euo pipefail
D=${1:-target/release/dahm}
work=$(mktemp -d)
out=scaling.tsv
echo -e "arm\tmodules\trun\twall_s\tpeak_mb" > "$out"
for k in rps vgt; do
  for n in 20 50 100 200; do
    m="$work/$k$n.urdf"
    "$D" model generate "$k" --modules "$n" -o "$m" > /dev/null
    c4=$(printf '4%.0s' $(seq 1 "$n")); c8=$(printf '8%.0s' $(seq 1 "$n"))
    for run in fk check plan plan-free; do
      case $run in
        fk) args=(fk --model "$m" --config "$c8");;
        check) args=(check collision --model "$m" --transitions 100);;
        plan) args=(plan --model "$m" --target "$c4" --no-record);;
        plan-free) args=(plan --model "$m" --target "$c4" --obstacles none --no-record);;
      esac
      /usr/bin/time -f "%e %M" -o "$work/t" "$D" "${args[@]}" > /dev/null 2>&1 || true
      read -r wall kb < "$work/t"
      echo -e "$k\t$n\t$run\t$wall\t$((kb / 1024))" | tee -a "$out"
    done
  done
done
rm -rf "$work"
