#!/usr/bin/env bash
# Cost per particle-step and bytes per particle at 1e4, 1e5 and 1e6 particles: a bed
# (experiments/scenes/bench-bed.toml) of n x n x 22 spheres on a lattice of 1.01 diameters that
# collapses into contact, run for 10000 steps of 1e-6 s on one core. Every size has the same
# 22 layers (so the same contacts per particle); only the floor grows. The cost per
# particle-step should stay flat as n grows. Printed per size: the whole run's wall time and
# its cost per particle-step (setup, insertion and the final metrics included), the step
# loop's (`measured_wall_s`: the steps with their output samples) and the stages' thread CPU
# per particle-step (forces, integration, neighbour build, exchange), and the state digest.
#
#   benches/scaling.sh [n...]     (default: 22 67 213, i.e. 1.06e4, 9.9e4, 9.98e5 particles)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${DEMBAL_BIN:-target/release/dembal}
[ -x "$bin" ] || cargo build --release
sizes=("$@")
[ ${#sizes[@]} -gt 0 ] || sizes=(22 67 213)
printf "%10s %8s %10s %16s %10s %10s %26s %10s %10s %17s\n" particles steps wall_s particle_steps/s ns/p-step loop_ns "stages ns (f/i/n/x)" bytes/p contacts digest
for n in "${sizes[@]}"; do
  read -r side top height count < <(python3 -c "d=0.002; s=1.01*d; L=(${n}-1)*s+d; T=21*s+d; print(L, T, 1.4*T, ${n}*${n}*22)")
  out=$(taskset -c "${BENCH_CPU:-0}" "$bin" sim experiments/scenes/bench-bed.toml -q --json \
    --set "domain.max=[$side, $side, $height]" --set "walls.0.max=[$side, $side, $height]" \
    --set "insertion.0.region.max=[$side, $side, $top]" --set "insertion.0.count=$count")
  python3 - "$out" <<'PY'
import json, sys
s = json.loads(sys.argv[1])
ps = s['particles'] * s['steps']
stages = "/".join(f"{1e9 * s['stage_' + k + '_s'] / ps:.1f}" for k in ("forces", "integrate", "neighbour", "exchange"))
print(f"{s['particles']:>10} {s['steps']:>8} {s['wall_s']:>10.2f} {s['particle_steps_per_s']:>16.4e} "
      f"{1e9 / s['particle_steps_per_s']:>10.1f} {1e9 * s['measured_wall_s'] / ps:>10.1f} {stages:>26} "
      f"{s['bytes_per_particle']:>10.0f} {s['metrics']['contacts']:>10.0f} {s['state_digest']:>17}")
PY
done
