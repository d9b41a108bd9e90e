#!/usr/bin/env bash
# Runs every fuzz target (or those named) under libFuzzer with AddressSanitizer until it has
# done RUNS executions or SECONDS seconds, whichever comes first, two targets at a time; then
# prints one markdown row per target for docs/reliability.md. Needs the nightly toolchain and
# cargo-fuzz (`cargo install cargo-fuzz --locked`).
#
#   fuzzing/run.sh [target...]          RUNS=1000000 SECONDS_EACH=600 by default
#
# Each target's work corpus is target/fuzz/corpus/<target> (grown from fuzzing/corpus/<target>,
# which is only read), its log target/fuzz/<target>.log; a crash leaves its input in
# fuzzing/libfuzzer/artifacts/<target>/ and fails the target's row.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-1000000}
SECONDS_EACH=${SECONDS_EACH:-600}
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=(weights calibration config_file config_record episode_record shard_manifest fsw_abi stack_abi)
fi
cargo +nightly fuzz build --fuzz-dir fuzzing/libfuzzer -O
mkdir -p target/fuzz
run_one() {
    t=$1
    mkdir -p "target/fuzz/corpus/$t"
    # -timeout: an input running past 10 s is a hang; -rss_limit_mb: past 2 GiB, out of memory.
    if cargo +nightly fuzz run --fuzz-dir fuzzing/libfuzzer -O "$t" \
        "target/fuzz/corpus/$t" "fuzzing/corpus/$t" -- \
        -runs="$RUNS" -max_total_time="$SECONDS_EACH" -timeout=10 -rss_limit_mb=2048 \
        -print_final_stats=1 > "target/fuzz/$t.log" 2>&1; then
        echo "$t ok" > "target/fuzz/$t.status"
    else
        echo "$t FAILED" > "target/fuzz/$t.status"
    fi
}
export -f run_one
export RUNS SECONDS_EACH
printf '%s\n' "${targets[@]}" | xargs -P 2 -I{} bash -c 'run_one {}'
echo "| target | executions | seconds | exec/s | coverage (edges) | corpus kept | result |"
echo "|---|---:|---:|---:|---:|---:|---|"
for t in "${targets[@]}"; do
    log="target/fuzz/$t.log"
    runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
    secs=$(grep -o 'Done [0-9]* runs in [0-9]* second' "$log" | grep -o 'in [0-9]*' | grep -o '[0-9]*' || echo "?")
    speed=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
    cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*' || echo "?")
    kept=$(find "target/fuzz/corpus/$t" -type f | wc -l)
    result=$(cut -d' ' -f2 "target/fuzz/$t.status")
    [ "$result" = ok ] && result="0 crashes, 0 timeouts, 0 out-of-memory"
    echo "| \`$t\` | $runs | $secs | $speed | $cov | $kept | $result |"
done
