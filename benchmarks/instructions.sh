#!/usr/bin/env bash
# Instructions per closed-loop step of the paper scenario, counted by callgrind (exact and
# repeatable, unlike a timing on a shared machine): the whole 100 s run at 1 kHz, minus a run of
# 1 step (set-up), over the steps in between. Usage: benchmarks/instructions.sh [STEPS]
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-100000}
cargo build --release --quiet -p mluas-sim --example paper_steps
bin=target/release/examples/paper_steps
count() {
    valgrind --tool=callgrind --callgrind-out-file=/dev/null "$bin" "$1" 2>&1 | sed -n 's/.*Collected : \([0-9]*\).*/\1/p'
}
one=$(count 1)
all=$(count "$steps")
echo "instructions: $all for $steps steps, $one for 1 step"
python3 -c "print(f'per closed-loop step: {($all - $one) / ($steps - 1):.0f} instructions')"
