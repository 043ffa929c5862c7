#!/usr/bin/env bash
# Speed-up of virtual ranks on threads: the drum (experiments/scenes/drum-small.toml) and
# packing-1e5 (experiments/scenes/packing-1e5.toml), both on their 8 ranks, run on 1 thread
# and on more (`dembal sim --threads N`), interleaved, median of REPEATS runs each. Prints per
# scene and thread count the median wall seconds of the step loop (`measured_wall_s`) and of
# the whole run, the particle-steps per second and the speed-up over one thread, and checks
# that every run ends in the same state digest. The load average before and after is printed:
# a speed-up measured beside other work says little (run it with nothing else running).
#
#   benches/threads.sh                        # 1 and 2 threads, drum to 1 s, packing to 0.02 s
#   THREADS="1 2 4" REPEATS=5 benches/threads.sh
#   DRUM_END=0.2 PACK_END=0.003 benches/threads.sh   # a shorter run
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${DEMBAL_BIN:-target/release/dembal}
[ -x "$bin" ] || cargo build --release
read -r -a threads <<< "${THREADS:-1 2}"
repeats=${REPEATS:-3}
drum_end=${DRUM_END:-1.0}
pack_end=${PACK_END:-0.02}
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
echo "cores: $(nproc); load before: $(cut -d' ' -f1-3 /proc/loadavg)"
run() { # name scene end threads repeat
  "$bin" sim "$2" -q --json --threads "$4" --set "end_time=$3" > "$out/$1-$4-$5.json"
}
for rep in $(seq 1 "$repeats"); do
  for t in "${threads[@]}"; do
    run drum experiments/scenes/drum-small.toml "$drum_end" "$t" "$rep"
    run packing-1e5 experiments/scenes/packing-1e5.toml "$pack_end" "$t" "$rep"
  done
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
python3 - "$out" "$repeats" "${threads[@]}" <<'PY'
import json, statistics, sys
out, repeats, threads = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
print(f"{'scene':<12} {'threads':>7} {'particles':>9} {'steps':>7} {'loop_s':>9} {'wall_s':>9} "
      f"{'particle_steps/s':>16} {'speed-up':>8}")
for name in ["drum", "packing-1e5"]:
    runs = {t: [json.load(open(f"{out}/{name}-{t}-{r}.json")) for r in range(1, repeats + 1)]
            for t in threads}
    digests = {s["state_digest"] for rs in runs.values() for s in rs}
    assert len(digests) == 1, f"{name}: the thread counts end in different states: {digests}"
    base = statistics.median(s["measured_wall_s"] for s in runs[threads[0]])
    for t in threads:
        rs = runs[t]
        loop = statistics.median(s["measured_wall_s"] for s in rs)
        wall = statistics.median(s["wall_s"] for s in rs)
        # particle_steps_per_s is over the whole run: back to particle-steps, over the loop.
        rate = rs[0]["particle_steps_per_s"] * rs[0]["wall_s"] / loop
        print(f"{name:<12} {t:>7} {rs[0]['particles']:>9} {rs[0]['steps']:>7} {loop:>9.2f} "
              f"{wall:>9.2f} {rate:>16.4e} {base / loop:>7.2f}x")
print("(median of", repeats, "runs each; loop_s: the step loop, wall_s: the whole run with setup;"
      " the speed-up is of loop_s; one state digest for every run)")
PY
