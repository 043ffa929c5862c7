#!/usr/bin/env bash
# The replay sweep: the 1 000 balancing configurations of experiments/replay-sweep.toml (5
# partitioners x 4 schemes x 2 weight models x 5 values of alpha/beta x ranks 8, 16, 32, 64,
# 128) replayed on one recorded drum trajectory by `dembal run --jobs 2`, into a fresh results
# folder. The trace (drum-small shortened: 3 000 particles dropped onto the mantle turning at
# 10 rad/s, 0.5 s = 50 000 steps on one rank, intervals of 0.01 s; about 25 s here) is
# recorded first when it is missing.
#
#   benches/replay_sweep.sh        (JOBS=2, OUT=results/replay-sweep-bench: removed first)
#
# Prints the machine (cores, CPU, load average before and after: the figures are only as
# good as the cores were free), the configurations, the wall time and configurations per
# second, the CPU seconds, and where the thread time went, from the runs table: inside
# `replay::replay` (of it the partitioner's measured time at rebalances) and the runner's
# own remainder (planning, part files, merge). The issue's target: 1 000 configurations in
# under a minute on the 2-core machine.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${DEMBAL_BIN:-target/release/dembal}
[ -x "$bin" ] || cargo build --release
jobs=${JOBS:-2}
out=${OUT:-results/replay-sweep-bench}
trace=results/traces/replay-sweep-drum.trace
if [ ! -f "$trace" ]; then
  mkdir -p "$(dirname "$trace")"
  echo "recording $trace"
  "$bin" sim experiments/scenes/drum-small.toml -q --trace "$trace" --trace-every 0.01 \
    --set insertion.0.count=3000 --set insertion.0.per_batch=3000 \
    --set 'insertion.0.region={ min = [-0.0165, -0.038, -0.044], max = [0.0165, 0.038, 0.005] }' \
    --set walls.0.rotate.omega=10.0 --set end_time=0.5 --set balance.ranks=1 >/dev/null
fi
rm -rf "$out"
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
timing=$(mktemp)
trap 'rm -f "$timing"' EXIT
/usr/bin/time -f "%e %U %S" -o "$timing" \
  "$bin" run experiments/replay-sweep.toml --jobs "$jobs" --quiet --output "$out"
echo "load average after:  $(cut -d' ' -f1-3 /proc/loadavg)"
read -r wall user sys <"$timing"
python3 - "$out/runs.parquet" "$wall" "$user" "$sys" "$jobs" <<'PY'
import sys
path, wall, user, sys_s, jobs = sys.argv[1], *map(float, sys.argv[2:5]), int(sys.argv[5])
try:
    import pyarrow.parquet as pq
    t = pq.read_table(path, columns=["replay_wall_s", "lb_partition_measured_s", "run_wall_s"])
    col = lambda c: sum(x for x in t.column(c).to_pylist() if x is not None)
    n = t.num_rows
except ImportError:
    n = None
if n is None:
    print(f"wall {wall:.1f} s, CPU {user + sys_s:.1f} s (pyarrow missing: no breakdown)")
    sys.exit(0)
print(f"{n} configurations in {wall:.1f} s wall: {n / wall:.1f} configurations/s "
      f"(--jobs {jobs}); CPU {user:.1f} s user + {sys_s:.1f} s system")
replay, part = col("replay_wall_s"), col("lb_partition_measured_s")
thread = jobs * wall
print(f"thread time {thread:.1f} s: replay {replay:.1f} s ({100 * replay / thread:.0f} %), of it "
      f"the partitioner at rebalances {part:.1f} s; the runner's own (planning, parts, merge, "
      f"idle tail) {thread - replay:.1f} s ({100 * (thread - replay) / thread:.0f} %)")
PY
