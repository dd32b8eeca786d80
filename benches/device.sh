#!/usr/bin/env bash
# The planner on a real GPU, in under five minutes once built: `automoma bench` (the paper's Fig. 4
# benchmark) on --backend gpu and on --backend cpu in the same session, then the planner's
# per-configuration criterion rows (f64 reference, f32 CPU kernel, GPU batch). Meant for a lent
# device machine (the `device` tool runs it from the repository root); runs anywhere, on
# whatever adapter wgpu finds (on a machine without a GPU, Mesa's software one: slow, not a GPU
# figure).
#
#   benches/device.sh            # builds release, writes results under $OUT (or target/device)
#   AUTOMOMA=path/to/automoma benches/device.sh   # a prebuilt binary (skips the build)
#
# Output: gpu.json, cpu.json (`automoma bench --json`), planner.txt (criterion), adapter.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-target/device}"
mkdir -p "$out"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
chmod 700 "$XDG_RUNTIME_DIR"
bin="${AUTOMOMA:-target/release/automoma}"
if [ ! -x "$bin" ]; then
  cargo build --release --locked
  bin=target/release/automoma
fi
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv 2>/dev/null || echo "no nvidia-smi"; nproc; } | tee "$out/adapter.txt"
for backend in gpu cpu; do
  rm -rf "$out/cache-$backend"
  # A GPU the backend cannot open fails the run: say so and go on to the CPU figures.
  timeout 240 "$bin" bench -q --backend "$backend" --cache "$out/cache-$backend" --json "$out/$backend.json" pipelines/benchmark.toml \
    | tee "$out/$backend.txt" || echo "bench --backend $backend failed (exit $?)" | tee -a "$out/adapter.txt"
done
if [ "${SKIP_CRITERION:-0}" != 1 ]; then
  timeout 300 cargo bench --locked --bench planner -- --warm-up-time 1 --measurement-time 3 per_configuration \
    2>&1 | grep -E "^planner|time:|adapter|kernel:|configurations" | tee "$out/planner.txt" || true
fi
