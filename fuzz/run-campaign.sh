#!/usr/bin/env bash
# The fuzz campaign: every loader for RUNS executions (default 1e6) from the seed corpus
# in corpus/<target>, libFuzzer's 2 s timeout per input; crashes and timeouts land in
# artifacts/<target>/. Needs the nightly toolchain and cargo-fuzz (cargo install
# cargo-fuzz). Build once: cargo +nightly fuzz build -O --sanitizer none
set -uo pipefail
cd "$(dirname "$0")"
RUNS=${RUNS:-1000000}
for t in ${TARGETS:-code obstacles pneumatics calibration plan_file scenario urdf merge}; do
  mkdir -p corpus/$t artifacts/$t
  start=$(date +%s)
  cargo +nightly fuzz run -O --sanitizer none $t corpus/$t -- \
    -runs=$RUNS -timeout=2 -max_len=65536 -rss_limit_mb=4096 \
    -artifact_prefix=artifacts/$t/ > logs.$t.txt 2>&1
  code=$?
  echo "$t: exit $code, $(( $(date +%s) - start )) s, $(grep -E '^#[0-9]+.*DONE|Done [0-9]+ runs' logs.$t.txt | tail -1)"
done
