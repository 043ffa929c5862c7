#!/usr/bin/env bash
# dembal against Debian's LIGGGHTS on the packing-10k scene (same box, particles, materials,
# Hertz + tangential history + constant rolling friction, dt = 1e-6, 1e5 steps), one core
# each, interleaved so both see the same machine load, several neighbour skins each.
#
#   benches/vs_liggghts.sh [repeats] [steps]
#
# Prints particle-steps per second per code and skin (median over repeats) and the ratio of
# the two best. Needs `liggghts` (apt-get install liggghts) and a release build.
set -euo pipefail
cd "$(dirname "$0")/.."
repeats=${1:-3}
steps=${2:-100000}
end_time=$(python3 -c "print($steps * 1e-6)")
bin=${DEMBAL_BIN:-target/release/dembal}
[ -x "$bin" ] || cargo build --release
command -v liggghts >/dev/null || { echo "liggghts not installed (apt-get install liggghts)"; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
lig_in=../shared/bench/liggghts-packing-10k.in
[ -f "$lig_in" ] || lig_in=shared/bench/liggghts-packing-10k.in
dembal_skins=(0.0002 0.0004 0.0006)
lig_skins=(0.0001 0.0002 0.0004)
cpu=${BENCH_CPU:-0}
results="$work/results.tsv"
for r in $(seq "$repeats"); do
  for k in 0 1 2; do
    s=${dembal_skins[$k]}
    out=$(taskset -c "$cpu" "$bin" sim experiments/scenes/packing-10k.toml -q --json \
      --set end_time="$end_time" --set neighbour.skin="$s")
    rate=$(python3 -c "import json,sys; print(json.loads(sys.stdin.read())['particle_steps_per_s'])" <<<"$out")
    printf "dembal\t%s\t%s\n" "$s" "$rate" | tee -a "$results"
    ls=${lig_skins[$k]}
    sed "s/^neighbor .*/neighbor        $ls bin/" "$lig_in" > "$work/in.lig"
    (cd "$work" && taskset -c "$cpu" liggghts -var nsteps "$steps" -in in.lig -log none > lig.out 2>&1)
    loop=$(grep "Loop time of" "$work/lig.out" | tail -1 | awk '{print $4}')
    rate=$(python3 -c "print($steps * 10000 / $loop)")
    printf "liggghts\t%s\t%s\n" "$ls" "$rate" | tee -a "$results"
  done
done
python3 - "$results" <<'PY'
import sys, statistics, collections
rows = collections.defaultdict(list)
for line in open(sys.argv[1]):
    code, skin, rate = line.split()
    rows[(code, skin)].append(float(rate))
print("\ncode      skin (m)   median particle-steps/s   runs")
best = {}
for (code, skin), v in sorted(rows.items()):
    m = statistics.median(v)
    best[code] = max(best.get(code, 0), m)
    print(f"{code:<9} {skin:<10} {m:>24.4e}   {len(v)}")
print(f"\nbest dembal / best liggghts = {best['dembal'] / best['liggghts']:.2f}")
PY
