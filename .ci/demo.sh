#!/usr/bin/env bash
# The README's first command as a user runs it, on both of Mesa's software adapters: once on
# Vulkan (lavapipe) and once on OpenGL (llvmpipe, WGPU_BACKEND=gl, what a machine without a
# Vulkan driver has); each must exit 0 with renders, and the dataset must hold valid episodes of
# every task (and so every task kind) the demo names. Then a kill -9 loop during `release` that
# must leave no temp folder behind the next release (.ci/run runs the render tests on GL).
set -euo pipefail
cd "$(dirname "$0")/.."

renders_built() { # report.json -> number of render artefacts built in that run
  python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); print(sum(1 for a in r["artefacts"] if a["stage"]=="render" and a["status"]=="built"))' "$1"
}

check_demo() { # label report.json
  local frames
  frames=$(python3 -c 'import glob,pyarrow.parquet as pq; print(sum(pq.read_metadata(f).num_rows for f in glob.glob("out/demo/renders/*/*.parquet")))')
  echo "$1: $(renders_built "$2") render artefacts built, $frames rendered frames in out/demo/renders"
  [ "$frames" -gt 0 ] || { echo "$1: the demo wrote no renders" >&2; exit 1; }
}

echo "== demo on Vulkan (lavapipe)"
rm -rf out/demo
cargo run --release --locked -- run pipelines/demo.toml --report "$PWD/target/demo-vulkan.json"
check_demo vulkan target/demo-vulkan.json

echo "== the demo's dataset has valid episodes of every task and task kind it names (DuckDB)"
python3 - pipelines/demo.toml out/demo/episodes.parquet <<'PY'
import sys, tomllib, duckdb
spec = tomllib.load(open(sys.argv[1], "rb"))
named = {(t["name"], t["kind"]) for t in spec["tasks"]}
rows = duckdb.sql(
    f"SELECT task, task_kind, count(*) FILTER (WHERE valid) AS valid, count(*) AS episodes "
    f"FROM read_parquet('{sys.argv[2]}') GROUP BY task, task_kind ORDER BY task"
).fetchall()
for r in rows:
    print(f"  {r[0]:<12} {r[1]:<11} {r[2]} valid of {r[3]} episodes")
have = {(r[0], r[1]) for r in rows if r[2] > 0}
missing = sorted(named - have)
kinds = sorted({k for _, k in named})
print(f"kinds named: {', '.join(kinds)}; tasks without valid episodes: {missing or 'none'}")
sys.exit(1 if missing else 0)
PY

echo "== demo on OpenGL (llvmpipe): the render artefacts are keyed by adapter, so they are drawn again"
WGPU_BACKEND=gl cargo run --release --locked -- run pipelines/demo.toml --report "$PWD/target/demo-gl.json"
check_demo gl target/demo-gl.json
# The render keys carry the adapter: every render artefact of the GL run must be another
# artefact than the Vulkan run's (drawn now, or cached from an earlier GL run).
python3 - target/demo-vulkan.json target/demo-gl.json <<'PY'
import json, sys
vk, gl = ({a["id"]: a for a in json.load(open(f))["artefacts"] if a["stage"] == "render"} for f in sys.argv[1:3])
same = [i for i in gl if gl[i]["key"] == vk[i]["key"]]
bad = [i for i in gl if gl[i]["status"] not in ("built", "cached")]
print(f"gl: {len(gl)} render artefacts, {len(same)} with the Vulkan run's key, {len(bad)} not built")
sys.exit(1 if same or bad or not gl else 0)
PY

echo "== kill -9 during release, 25 times or more"
df -h . | tail -1
bin=target/release/automoma
rel=target/kill-release/rel
rm -rf target/kill-release && mkdir -p target/kill-release
"$bin" --quiet release pipelines/demo.toml --out target/kill-release/clean >/dev/null
kills=0
for i in $(seq 1 40); do
  "$bin" --quiet release pipelines/demo.toml --out "$rel" >/dev/null 2>&1 &
  pid=$!
  sleep "0.$(( (i * 37) % 90 + 5 ))"
  if kill -9 "$pid" 2>/dev/null; then kills=$((kills + 1)); fi
  wait "$pid" 2>/dev/null || true
  rm -rf "$rel"   # a finished release is removed so the next one has work to do
done
echo "$kills of 40 releases killed"
[ "$kills" -ge 25 ] || { echo "only $kills releases were killed mid-way" >&2; exit 1; }
left=$(find target/kill-release -maxdepth 1 -name '.*automoma-tmp*' | wc -l)
echo "$left release staging folders left by the kills"
"$bin" --quiet release pipelines/demo.toml --out "$rel"
"$bin" verify "$rel"
stray=$(find target/kill-release -maxdepth 1 -name '.*automoma-tmp*' | wc -l)
tmp=$(find cache/tmp -mindepth 1 -maxdepth 1 2>/dev/null | wc -l)
echo "after the next release: $stray staging folders, $tmp entries in cache/tmp"
[ "$stray" -eq 0 ] && [ "$tmp" -eq 0 ] || { echo "temp folders survived the next release" >&2; exit 1; }
diff <(cd target/kill-release/clean && find . -type f ! -name manifest.json -exec sha256sum {} + | sort -k2) \
     <(cd "$rel" && find . -type f ! -name manifest.json -exec sha256sum {} + | sort -k2) \
  || { echo "the release after the kills differs from an uninterrupted one" >&2; exit 1; }
echo "the release after $kills kills matches an uninterrupted one"
