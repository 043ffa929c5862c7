#!/usr/bin/env bash
# Cost per particle-step on a settled bed at 1e4, 1e5 and 1e6 particles (issue 18: flat cost
# on the dense bed). benches/scaling.sh's bed collapses from a lattice 1.01 d apart into
# columns (coordination about 1.5 after its 1e4 steps); this one is settled: bench-dense
# (experiments/scenes/bench-dense.toml: packing-10k's materials and contact law, dt = 1e-6 s,
# 22 x 22 x 22 beads of 2 mm poured from a jittered lattice 1.25 d apart onto a floor,
# periodic along x and y) settled for SETTLE steps (default 2e5, 0.2 s), once, cached; then
# tiled K x K side by side (examples/tile_bed.rs: the same bed, its contacts and their springs
# in every copy, the copies joined through the periodic faces, so every particle starts in
# the forces it had; K = 1, 3, 10 give 1.06e4, 9.6e4, 1.06e6 particles) and STEPS steps of
# each timed from its checkpoint on one core (the restart sorts the tiled store into the
# Morton order of the wide box, as any run's is), with output samples only at its end (the
# scene's default cadence, a hundredth of the end time, would sample every 10-20 steps on the
# tiled beds, which start at step 1, and once on the untiled one). Printed per size:
# particles, the step loop's ns per particle-step (`measured_wall_s`, the figure to compare
# across sizes), the stages' thread CPU per particle-step, summed and each (forces,
# integration, neighbour build, exchange), the coordination number and
# kinetic energy at the end (the kinetic energy per copy the same at every size when the
# tiling is seamless), bytes per particle and the contact count. With REPEATS > 1 a summary
# follows: per size the median and the fastest of the step loop, and its ratio to the first
# size's run in the same sweep (minutes apart), median and range over the sweeps; on a
# machine whose speed drifts within the hour the sweep's ratio moves less than the times do.
#
# With ROUNDS=N the sizes run in one process instead (examples/flat_cost.rs): every bed
# restored side by side, then N rounds in which each steps about WORK particle-steps (default
# 2e6: a few tenths of a second) in turn on one core, so every size is timed within the same
# second of the machine; printed per round and summed up as the sweeps are (median, fastest,
# ratio to the first size within the round), with each bed's digest at the end.
#
#   REPEATS=1 STEPS=2000 benches/dense_scaling.sh [K...]     (default K: 1 3 10)
#   ROUNDS=30 benches/dense_scaling.sh                       (the sizes in one process)
#
# Environment: REPEATS (1: the sizes in turn, each repeat a sweep), STEPS (2000), SETTLE
# (200000), BENCH_CPU (0), DENSE_SCALING_CACHE (/var/tmp/dembal-dense-scaling: the settled bed,
# the templates and the tiled checkpoints; delete it after a change to the scene), DEMBAL_BIN
# (the release build), TILE_BIN (the tile_bed example's build), ROUNDS (0: the sweeps), WORK
# (2000000), FLAT_BIN (the flat_cost example's build). The 1e6 bed takes about 1 GB
# of memory, its tiled checkpoint about 0.5 GB of disk.
set -euo pipefail
cd "$(dirname "$0")/.."
repeats=${REPEATS:-1}
steps=${STEPS:-2000}
settle=${SETTLE:-200000}
cpu=${BENCH_CPU:-0}
cache=${DENSE_SCALING_CACHE:-/var/tmp/dembal-dense-scaling}
target=${CARGO_TARGET_DIR:-target}
bin=${DEMBAL_BIN:-$target/release/dembal}
tile=${TILE_BIN:-$target/release/examples/tile_bed}
[ -x "$bin" ] || cargo build --release
[ -x "$tile" ] || cargo build --release --example tile_bed
ks=("$@")
[ ${#ks[@]} -gt 0 ] || ks=(1 3 10)
scene=experiments/scenes/bench-dense.toml
t() { python3 -c "print(repr($1 * 1e-6))"; }
# The scene of K x K copies (into the array S): a box K times as wide (55 mm, 22 lattice
# spacings of 2.5 mm, per copy) whose insertion lattice holds the copies' count (its beads
# are replaced by the copies).
sets() {
  read -r side region count < <(python3 -c "print($1 * 0.055, $1 * 0.055 - 0.0005, $1 * $1 * 10648)")
  S=(--set "domain.max=[$side, $side, 0.0763]"
    --set "insertion.0.region.max=[$region, $region, 0.0545]" --set "insertion.0.count=$count")
}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$cache"

# --- the settled bed, once ------------------------------------------------------------------
src="$cache/settled/bench-dense_step$(printf %010d "$settle").ckpt"
if [ ! -f "$src" ]; then
  echo "settling the bed ($settle steps) into $cache/settled ..." >&2
  sets 1
  nice -n 10 "$bin" sim "$scene" -q --json --threads 1 "${S[@]}" \
    --set end_time="$(t $((settle + 1)))" --set output.checkpoint_every="$(t "$settle")" \
    --set output.dir="\"$cache/settled\"" > "$cache/settle.json"
  [ -f "$src" ] || { echo "no checkpoint $src after settling"; exit 1; }
fi

# --- each size's checkpoint: the template (the wide box after its insertion) with the copies --
for k in "${ks[@]}"; do
  ck="$cache/k$k.ckpt"
  [ -f "$ck" ] && continue
  if [ "$k" = 1 ]; then
    ln -s "$src" "$ck"
    continue
  fi
  echo "tiling $k x $k copies into $ck ..." >&2
  sets "$k"
  "$bin" sim "$scene" -q --json --threads 1 "${S[@]}" --set end_time="$(t 2)" \
    --set output.checkpoint_every="$(t 1)" --set output.dir="\"$cache/template-k$k\"" > /dev/null
  "$tile" "$src" "$cache/template-k$k/bench-dense_step0000000001.ckpt" "$k" "$ck"
  rm -rf "$cache/template-k$k"
done

rounds=${ROUNDS:-0}
if [ "$rounds" -gt 0 ]; then
  flat=${FLAT_BIN:-$target/release/examples/flat_cost}
  [ -x "$flat" ] || cargo build --release --example flat_cost
  beds=()
  for k in "${ks[@]}"; do
    sets "$k"
    beds+=("$cache/k$k.ckpt" "${S[@]}" --set end_time=1.0)
  done
  echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
  taskset -c "$cpu" "$flat" "$scene" "$rounds" "${WORK:-2000000}" "${beds[@]}"
  echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
  exit 0
fi

printf "%10s %8s %10s %10s %26s %8s %12s %10s %10s\n" particles steps loop_ns stages_ns "each (f/i/n/x)" coord "KE (J)" bytes/p contacts
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
for r in $(seq "$repeats"); do
  for k in "${ks[@]}"; do
    ck="$cache/k$k.ckpt"
    start=$([ "$k" = 1 ] && echo "$settle" || echo 1)
    sets "$k"
    "$bin" sim "$scene" -q --json --threads 1 "${S[@]}" --set end_time="$(t "$start")" \
      --restart "$ck" > "$work/base$k.json"
    taskset -c "$cpu" "$bin" sim "$scene" -q --json --threads 1 "${S[@]}" \
      --set end_time="$(t $((start + steps)))" --set output.every="$(t "$steps")" \
      --restart "$ck" > "$work/d$k.json"
    python3 - "$work/base$k.json" "$work/d$k.json" "$steps" "$r" "$work/rows" <<'PY'
import json, sys
b, d = (json.load(open(f)) for f in sys.argv[1:3])
steps = int(sys.argv[3])
ps = d["particles"] * steps
ns = [1e9 * (d[f"stage_{s}_s"] - b[f"stage_{s}_s"]) / ps
      for s in ("forces", "integrate", "neighbour", "exchange")]
st = "/".join(f"{x:.1f}" for x in ns)
m = d["metrics"]
print(f"{d['particles']:>10} {steps:>8} {1e9 * d['measured_wall_s'] / ps:>10.1f} {sum(ns):>10.1f} {st:>26} "
      f"{m['coordination_number']:>8.2f} {m['kinetic_energy_j']:>12.3e} "
      f"{d['bytes_per_particle']:>10.0f} {m['contacts']:>10.0f}")
with open(sys.argv[5], "a") as f:
    f.write(f"{sys.argv[4]} {d['particles']} {1e9 * d['measured_wall_s'] / ps}\n")
PY
  done
done
if [ "$repeats" -gt 1 ]; then
  python3 - "$work/rows" <<'PY'
import statistics, sys
rows = [line.split() for line in open(sys.argv[1])]
sizes = list(dict.fromkeys(int(n) for _, n, _ in rows))
ns = {(int(r), int(n)): float(x) for r, n, x in rows}
sweeps = sorted({int(r) for r, _, _ in rows})
print(f"{'particles':>10} {'median_ns':>10} {'fastest_ns':>10} {'sweep ratio: median':>20} {'range':>14}")
for n in sizes:
    xs = [ns[(r, n)] for r in sweeps]
    q = [ns[(r, n)] / ns[(r, sizes[0])] for r in sweeps]
    print(f"{n:>10} {statistics.median(xs):>10.1f} {min(xs):>10.1f} {statistics.median(q):>20.2f} "
          f"{min(q):>6.2f}-{max(q):.2f}")
PY
fi
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
