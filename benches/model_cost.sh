#!/usr/bin/env bash
# What the contact model costs: particle-steps/s of the bench bed (experiments/scenes/bench-bed.toml,
# 1e4 spheres collapsing into a bed, rolling resistance on) with the full model, without rolling
# resistance (contact.rolling = "none"), without tangential history (contact.tangential = "none"),
# the same two switches at (near) identical physics (below), and with the full model plus one extra far-away wall of another shape (a cylinder
# mantle around the whole box, never within a skin of a particle): a scene that uses only planes
# should pay nothing for the shapes it does not list.
#
# Gravity is raised to 1000 m/s^2 so that the lattice collapses within the run (coordination
# number 2.4 at the end of 10000 steps, against 1.4 at 9.81 m/s^2): the contact law is what the
# variants differ in, so the run should be contact-rich. Digests and contact counts show which
# variants share their physics (mu0:history = mu0:none, full = planes+far-cylinder).
#
# Variants run interleaved (one round = every variant once), RUNS rounds, on one core; the table
# gives the median of the rounds.
#
#   benches/model_cost.sh            (RUNS=3, END=0.01 simulated seconds = 10000 steps)
#   RUNS=5 END=0.004 BENCH_CPU=1 benches/model_cost.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/dembal
[ -x "$bin" ] || cargo build --release
runs=${RUNS:-3}
end=${END:-0.01}
cpu=${BENCH_CPU:-0}
scene=experiments/scenes/bench-bed.toml

# The bed's box is [0, 0.04444]^2 x [0, 0.06]: a cylinder of radius 0.06 about the box's vertical
# axis is at least 0.029 m (73 skins) from every particle inside it.
far_cyl=$(mktemp --suffix=.toml)
trap 'rm -f "$far_cyl"' EXIT
cat "$scene" - >"$far_cyl" <<'EOF'

[[walls]]
type = "cylinder"
name = "far"
ends = [[0.02222, 0.02222, -0.01], [0.02222, 0.02222, 0.07]]
radius = 0.06
caps = false
material = "glass"
EOF

# Pairs that isolate the cost of code at (near) identical physics, so the contact count is the
# same on both sides: mu = mu_r = 0 with tangential history vs none (bit-identical physics: with
# mu = 0 the history law's force is exactly zero), and mu_r = 1e-9 with the constant rolling
# law vs rolling none (torques 1e-9 of the real ones: the same bed). The first three variants
# are the real model switches on the real scene; their physics differ (a frictionless bed
# collapses further), so their rates mix code cost with contact count.
mu0="--set materials.glass.friction=0.0 --set materials.glass.rolling_friction=0.0"
names=(full no-rolling no-tangential mu0:history mu0:none mur1e-9:constant mur1e-9:none planes+far-cylinder)
args=(
  "$scene"
  "$scene --set contact.rolling=\"none\""
  "$scene --set contact.tangential=\"none\""
  "$scene $mu0"
  "$scene $mu0 --set contact.tangential=\"none\""
  "$scene --set materials.glass.rolling_friction=1e-9"
  "$scene --set materials.glass.rolling_friction=1e-9 --set contact.rolling=\"none\""
  "$far_cyl"
)
declare -A rate
for ((r = 1; r <= runs; r++)); do
  for k in "${!names[@]}"; do
    # shellcheck disable=SC2086
    out=$(taskset -c "$cpu" "$bin" sim ${args[$k]} -q --json \
      --set "end_time=$end" --set "gravity=[0.0, 0.0, -1000.0]")
    rate[$k]+="$(python3 -c 'import json,sys; s=json.loads(sys.argv[1]); print(s["particle_steps_per_s"], s["state_digest"][:12], int(s["metrics"]["contacts"]))' "$out");"
  done
done

printf "%-22s %18s %10s  %s\n" variant "particle-steps/s" "vs full" "runs (digest, contacts at end)"
python3 - "$runs" "${names[@]}" <<PY
import sys, statistics
runs = int(sys.argv[1]); names = sys.argv[2:]
raw = """$(for k in "${!names[@]}"; do echo "${rate[$k]}"; done)""".strip().split("\n")
med = []
for name, line in zip(names, raw):
    rows = [x.split() for x in line.strip(";").split(";")]
    vals = [float(x[0]) for x in rows]
    med.append((name, statistics.median(vals), vals, rows[0][1], rows[0][2]))
full = med[0][1]
for name, m, vals, dig, con in med:
    print(f"{name:<22} {m:>18.4e} {m / full:>10.3f}  {' '.join(f'{v:.3e}' for v in vals)} ({dig}, {con})")
PY
