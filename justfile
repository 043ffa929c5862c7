# dembal tasks. Every recipe is a plain cargo command (the README's quick start uses those).
# The release profile serves runs, tests and benchmarks alike, so they share one build.

# Run an experiment matrix (default: the main job), then print its report.
run-matrix experiment="experiments/quick.toml" *args="--jobs 2":
    cargo run --release -- run {{experiment}} {{args}}
    cargo run --release -- report {{experiment}}

# The test suite (one integration binary plus unit tests), release profile.
test *args:
    cargo test --release --workspace {{args}}

# Benchmarks (criterion, partitioners crate).
bench *args:
    cargo bench --workspace {{args}}

# The report of an experiment (its results folder, or its experiment file).
report dir="results/quick":
    cargo run --release -- report {{dir}}

# The physics verification suite.
validate:
    cargo run --release -- validate

# List the runs of an experiment and which have finished, without running anything.
dry-run experiment="experiments/quick.toml" *args:
    cargo run --release -- run {{experiment}} --dry-run {{args}}
