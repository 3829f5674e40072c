#!/usr/bin/env bash
# lagrt's BVH against Embree's single-ray kernel, side by side in one run, one thread,
# same meshes, same camera, same ray counts. Needs Debian's libembree-dev (Embree 3).
# Usage: benches/embree/compare.sh [WIDTHxHEIGHT]
set -euo pipefail
cd "$(dirname "$0")/../.."
size=${1:-1024x1024}
w=${size%x*}; h=${size#*x}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cc -O2 benches/embree/embree_bench.c -lembree3 -lm -o "$tmp/embree_bench"
cargo build --release --quiet
lagrt=target/release/lagrt
# The icosphere as an OBJ file, so both engines read the same triangles.
"$lagrt" subdivide builtin:icosphere:6 --method simple:0 --out "$tmp/icosphere6.obj" >/dev/null
printf '%-14s %-11s %12s %12s %8s %10s %10s\n' mesh rays lagrt_Mray/s embree_Mray/s ratio lagrt_hits embree_hits
for mesh in "$tmp/icosphere6.obj" assets/meshes/bunny.obj; do
  for kind in coherent incoherent; do
    e=$("$tmp/embree_bench" "$mesh" "$kind" "$w" "$h")
    l=$("$lagrt" bench "$mesh" --rays "$kind" --size "$size" --threads 1 --stats json)
    python3 - "$mesh" "$kind" "$e" "$l" <<'PY'
import json, os, sys
mesh, kind, e, l = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), json.loads(sys.argv[4])
print(f"{os.path.basename(mesh):<14} {kind:<11} {l['mrays_per_s']:12.2f} {e['mrays_per_s']:12.2f} "
      f"{l['mrays_per_s'] / e['mrays_per_s']:8.2f} {l['hits']:10d} {e['hits']:10d}")
PY
  done
done
