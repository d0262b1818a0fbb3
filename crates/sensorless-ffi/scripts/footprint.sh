#!/bin/sh
# The C ABI's footprint on the host (docs/c-api.md, "Footprint"): the stack high-water mark of one
# step and the instructions per step, for the release static library with the platform maths (std)
# and with the pure-Rust maths (no_std + libm, what a microcontroller build uses).
#
#   crates/sensorless-ffi/scripts/footprint.sh
#
# Needs a C compiler ($CC, default cc) and valgrind. The steps are the start-up that
# tests/c_replay.rs records (run first, in the test profile, which also prints the test build's
# stack figure); each library replays them, the std one must reproduce the recorded outputs bit for
# bit. Instructions are x86-64 instructions counted by callgrind inside sl_drive_step (inclusive),
# split by the phase before the step: replay_step_run (run phase) and replay_step_startup (the rest).
set -eu

root=$(cd "$(dirname "$0")/../../.." && pwd)
cd "$root"
cc=${CC:-cc}
out=target/tmp/sensorless-ffi-footprint
recorded=target/tmp/sensorless-ffi-c-replay
mkdir -p "$out"

echo "== test build (cargo test profile): recording the start-up"
if ! log=$(cargo test -p sensorless-ffi --test c_replay -- --nocapture 2>&1); then
    echo "$log" >&2
    exit 1
fi
echo "$log" | grep 'C replay'

# Inclusive Ir of a function in a callgrind profile.
inclusive() {
    callgrind_annotate --inclusive=yes --threshold=100 "$1" 2>/dev/null |
        awk -v f="$2" '$0 ~ ":" f " " { gsub(",", "", $1); print $1; exit }'
}

for variant in std libm; do
    if [ "$variant" = std ]; then
        cargo build -q --release -p sensorless-ffi
    else
        cargo build -q --release -p sensorless-ffi --no-default-features --features libm
    fi
    cp target/release/libsensorless_ffi.a "$out/libsensorless_ffi-$variant.a"
    exe="$out/replay-$variant"
    "$cc" -std=c11 -O2 -Wall -Wextra -Werror -I crates/sensorless-ffi/include \
        crates/sensorless-ffi/tests/c/replay.c "$out/libsensorless_ffi-$variant.a" -Wl,-z,now -o "$exe" \
        -lgcc_s -lutil -lrt -lpthread -lm -ldl -lc
    echo "== release, $variant maths"
    summary=$("$exe" "$recorded/samples.hex" "$out/outputs-$variant.hex")
    echo "$summary"
    if cmp -s "$out/outputs-$variant.hex" "$recorded/outputs.hex"; then
        echo "outputs: identical to the recording"
    elif [ "$variant" = libm ]; then
        # Other sin/cos roundings: the replayed drive drifts from the recorded one, and since the
        # recorded currents do not answer its own voltages, the drift grows until the estimator's
        # divergence monitor stops it. Its run-phase figure covers the run steps before that.
        echo "outputs: leave the recording (other sin/cos roundings, an open-loop replay)"
    else
        echo "outputs: differ from the recording" >&2
        exit 1
    fi
    valgrind -q --tool=callgrind --callgrind-out-file="$out/callgrind-$variant.out" \
        "$exe" "$recorded/samples.hex" "$out/outputs-$variant-cg.hex" >/dev/null
    steps=$(echo "$summary" | awk '{ print $2 }')
    run_steps=$(echo "$summary" | awk '{ print $4 }')
    all=$(inclusive "$out/callgrind-$variant.out" sl_drive_step)
    run=$(inclusive "$out/callgrind-$variant.out" replay_step_run)
    startup=$(inclusive "$out/callgrind-$variant.out" replay_step_startup)
    awk -v all="$all" -v run="$run" -v startup="$startup" -v n="$steps" -v nr="$run_steps" 'BEGIN {
        printf "instructions per step: mean %.0f over %d steps; run phase %.0f over %d; others %.0f over %d\n",
            all / n, n, run / nr, nr, startup / (n - nr), n - nr
    }'
done
