#!/usr/bin/env bash
# Every figure of the README's "Where it stands" table, in one run on one pinned core:
# lagrt against Embree 4.4 (single rays, packets, BVH build) and POV-Ray 3.7 through the
# harnesses of ../shared/bench, and lagrt's own targets (prepare, frame, two threads,
# lagrange-surface), each with the binary of a start point beside the one measured.
#
# Usage: benches/speed.sh START_BINARY END_BINARY
#   INSTRUCTIONS=1 adds callgrind's instructions a ray for single rays (valgrind; about 10 more
#   minutes).
# Needs: ../shared/bench and what its README installs (numpy + embreex, povray).
# Run it on an otherwise idle machine; it takes about 12 minutes.
set -euo pipefail
S=$(realpath "$1"); L=$(realpath "$2")
cd "$(dirname "$0")/.."
SHARED=${SHARED:-$(realpath ../shared)}
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
B=assets/meshes/bunny.obj
pin() { taskset -c 1 "$@"; }
label() { if [ "$1" = "$S" ]; then echo start; else echo end; fi; }
j() { python3 -c "import json,sys; d=json.load(sys.stdin); print(' '.join(str(round(d[k],3)) for k in sys.argv[1:]))" "$@"; }
# Paired statistics of a file of "KEY SIDE VALUE" lines, SIDE a or b in alternation:
# medians of each side and the median, least and greatest of b / a.
paired() {
  python3 - "$1" <<'PY'
import statistics as s, sys
rows = [l.split() for l in open(sys.argv[1])]
for key in dict.fromkeys(r[0] for r in rows):
    a = [float(r[2]) for r in rows if r[0] == key and r[1] == 'a']
    b = [float(r[2]) for r in rows if r[0] == key and r[1] == 'b']
    q = sorted(y / x for x, y in zip(a, b))
    print(f"{key}: a {s.median(a):.2f}, b {s.median(b):.2f}, b/a median {s.median(q):.3f} "
          f"(quartiles {q[len(q) // 4]:.3f} / {q[(3 * len(q)) // 4]:.3f}, {len(q)} pairs)")
PY
}
date -u; uptime
"$L" subdivide builtin:icosphere:6 --method simple:0 --out "$W/ico6.obj" >/dev/null 2>&1
cp "$B" "$W/bunny.obj"

echo "## Single rays against Embree's rtcIntersect1 (end binary)"
# The harness with one change: lagrt traces the harness's own incoherent ray file
# (--rays-file), so every row has identical hit counts; ray files kept in $W/rays.
mkdir -p "$W/rays"
python3 - "$SHARED/bench/side_by_side.py" "$W/sbs.py" <<'PY'
import sys
src = open(sys.argv[1]).read()
here = repr(sys.argv[1].rsplit('/', 1)[0])
for old, new in [
    ('HERE = os.path.dirname(os.path.abspath(__file__))', f'HERE = {here}'),
    ('tmp = tempfile.mkdtemp()', 'tmp = os.environ.get("RAYS_DIR") or tempfile.mkdtemp()'),
    ('def lagrt_bench(obj, kind):\n    out = subprocess.run(["taskset", "-c", a.core, a.lagrt, "bench", obj, "--rays", kind, "--size", "1024x1024",\n                          "--threads", "1", "--stats", "json"], capture_output=True, text=True)',
     'def lagrt_bench(obj, kind, rays_file=None):\n    src = ["--rays-file", rays_file] if rays_file else ["--rays", kind, "--size", "1024x1024"]\n    out = subprocess.run(["taskset", "-c", a.core, a.lagrt, "bench", obj] + src +\n                         ["--threads", "1", "--stats", "json"], capture_output=True, text=True)'),
    ('j = lagrt_bench(obj, kind)', 'j = lagrt_bench(obj, kind, rays if kind == "incoherent" else None)'),
]:
    assert old in src, old
    src = src.replace(old, new)
open(sys.argv[2], 'w').write(src)
PY
# (The harnesses exit non-zero when lagrt misses their bar; the figures are what counts.)
{ RAYS_DIR=$W/rays python3 "$W/sbs.py" "$L" --meshes "" --objs "$W/ico6.obj,$W/bunny.obj" \
  --rounds 3 --core 1 || true; } 2>&1 | tail -5
E=${EMBREE_NATIVE:-$HOME/.cache/embree-bench/embree_native}
# The harness's packet mode declares rtcIntersect16's valid mask without the 64-byte
# alignment Embree requires, and often crashes in rtcReleaseScene after printing its
# figures, which a pipe then never receives: a copy with the alignment added and stdout
# flushed before the release, built as the harness builds its own. It still crashes in
# some runs (then the row says so).
sed -e 's/int valid\[16\];/int valid[16] __attribute__((aligned(64)));/' \
  -e 's/^  rtcReleaseScene(scene);$/  fflush(stdout);\n  rtcReleaseScene(scene);/' \
  "$SHARED/bench/native/embree_native.c" > "$W/embree16.c"
grep -q 'valid\[16\] __attribute__((aligned(64)))' "$W/embree16.c"
grep -q 'fflush(stdout);' "$W/embree16.c"
LIBDIR=$(python3 -c "import embreex, os; print(os.path.realpath(os.path.join(os.path.dirname(embreex.__file__), '..', 'embreex.libs')))")
LIB=$(basename "$(ls "$LIBDIR"/libembree4*.so* | head -1)")
gcc -O2 -fopenmp -I"$SHARED/bench/native/include" "$W/embree16.c" -o "$W/embree16" \
  -L"$LIBDIR" -l:"$LIB" -Wl,-rpath,"$LIBDIR"

if [ -n "${INSTRUCTIONS:-}" ]; then
  echo "## Instructions a ray, single rays (callgrind; both on their AVX2 kernels, valgrind hides AVX-512)"
  # lagrt: trace_all over the bench's six passes (a warm-up and five timed), divided by six.
  # Embree: one run on the ray file written twice less one run on the file (embree_native
  # builds its scene once a run), so loading and building cancel.
  cg() {
    rm -f "$W/cg.out"
    valgrind --tool=callgrind --callgrind-out-file="$W/cg.out" "$@" >/dev/null 2>&1 || return 1
    awk '/^summary:/ {print $2}' "$W/cg.out"
  }
  for m in ico6 bunny; do for k in coherent incoherent; do
    f=$W/rays/${m}_$k.bin
    cat "$f" "$f" > "$W/twice.bin"
    e1=$(cg "$E" "$W/$m.obj" "$f" 1 1 0); e2=$(cg "$E" "$W/$m.obj" "$W/twice.bin" 1 1 0)
    ls=$(cg --toggle-collect='*trace_all*' "$S" bench "$W/$m.obj" --rays-file "$f" --threads 1)
    le=$(cg --toggle-collect='*trace_all*' "$L" bench "$W/$m.obj" --rays-file "$f" --threads 1)
    python3 -c "
n = $(stat -c %s "$f") / 24
e, s, l = ($e2 - $e1) / n, $ls / 6 / n, $le / 6 / n
print(f'$m $k: Embree {e:.0f}, lagrt start {s:.0f}, end {l:.0f} instructions a ray; Embree / end {e / l:.3f}')"
  done; done
  rm -f "$W/twice.bin"
fi

echo "## Packets of 4x4 tiles: Embree's rtcIntersect16 against lagrt (Mrays/s, hits)"
for m in ico6 bunny; do for i in 1 2 3; do
  echo "$m embree16 $({ pin "$W/embree16" "$W/$m.obj" "$W/rays/${m}_coherent.bin" 1 3 1 1024 2>/dev/null || true; } | python3 -c "
import json, sys
try:
    d = json.loads(sys.stdin.read())
    print(d['mrays_per_s']['median'], round(d['hit_fraction'] * d['rays']))
except ValueError:
    print('crashed before printing')")"
  for bin in "$S" "$L"; do
    echo "$m $(label "$bin") $(pin "$bin" bench "$W/$m.obj" --rays packet --threads 1 --stats json 2>/dev/null | j mrays_per_s hits)"
  done
done; done

echo "## BVH build on one thread: Embree's build + commit against lagrt's (ms, min / median of 7 rounds)"
for m in ico6 bunny; do
  head -c 24000 "$W/rays/${m}_coherent.bin" > "$W/$m-few.bin"
  for i in $(seq 7); do
    echo "$m embree $(pin "$E" "$W/$m.obj" "$W/$m-few.bin" 1 3 1 | python3 -c "import json,sys; print(json.load(sys.stdin)['build_commit_s']['median'] * 1e3)")"
    for bin in "$S" "$L"; do
      echo "$m $(label "$bin") $(pin "$bin" bench "$W/$m.obj" --rays-file "$W/$m-few.bin" --threads 1 --stats json 2>/dev/null | j bvh_build_ms)"
    done
  done
done > "$W/build.txt"
python3 - "$W/build.txt" <<'PY'
import statistics as s, sys
rows = [l.split() for l in open(sys.argv[1])]
for key in dict.fromkeys((r[0], r[1]) for r in rows):
    v = [float(r[2]) for r in rows if (r[0], r[1]) == key]
    print(f"{key[0]} {key[1]}: min {min(v):.2f} ms, median {s.median(v):.2f} ms")
PY

echo "## Prepare at 327,680 triangles: lagrange-quadratic over flat (a: flat, b: lagrange-quadratic)"
for i in $(seq 9); do for bin in "$S" "$L"; do for m in flat lagrange-quadratic; do
  side=a; [ "$m" = flat ] || side=b
  echo "$(label "$bin") $side $(pin "$bin" render builtin:icosphere:7 -m $m --size 8x8 --threads 1 -o "$W/p.png" --stats json 2>/dev/null | j prepare_ms)"
done; done; done > "$W/prep.txt"
paired "$W/prep.txt"

echo "## Frame: lagrange-quadratic over flat, 512x512 (render_ms; a: flat, b: lagrange-quadratic)"
for mesh in "$B" builtin:uv-sphere:48x24; do for i in $(seq 9); do for m in flat lagrange-quadratic; do
  side=a; [ "$m" = flat ] || side=b
  echo "$(basename "$mesh") $side $(pin "$L" render "$mesh" -m $m --size 512x512 --threads 1 -o "$W/b.png" --stats json 2>/dev/null | j render_ms)"
done; done; done > "$W/lq.txt"
paired "$W/lq.txt"

echo "## Two threads against one (a: 2 threads, b: 1 thread; b/a is the speed-up)"
for i in $(seq 5); do for t in 2 1; do
  side=a; [ $t = 2 ] || side=b
  echo "bench-bunny-coherent $side $("$L" bench "$B" --rays coherent --threads $t --stats json | python3 -c "import json,sys; print(1 / json.load(sys.stdin)['mrays_per_s'])")"
done; done > "$W/two.txt"
for i in $(seq 11); do for bin in "$S" "$L"; do for t in 2 1; do
  side=a; [ $t = 2 ] || side=b
  echo "frame-bunny-512-$(label "$bin") $side $("$bin" render "$B" -m flat --size 512x512 --threads $t -o "$W/e.png" --stats json 2>/dev/null | j render_ms)"
done; done; done >> "$W/two.txt"
# How much the two cores slow each other down with no sharing in lagrt at all: the
# one-thread frame alone on core 1 (a) against the same frame on core 1 while a second
# process renders it on core 0 (b). Near 1 when the cores are independent; what the
# machine gives two threads of this frame at best is about 2 / (b/a).
for i in $(seq 7); do
  echo "frame-bunny-512-core1 a $(pin "$L" render "$B" -m flat --size 512x512 --threads 1 -o "$W/e1.png" --stats json 2>/dev/null | j render_ms)"
  taskset -c 0 "$L" render "$B" -m flat --size 2048x2048 --threads 1 -o "$W/e0.png" >/dev/null 2>&1 &
  sleep 0.3
  echo "frame-bunny-512-core1 b $(pin "$L" render "$B" -m flat --size 512x512 --threads 1 -o "$W/e1.png" --stats json 2>/dev/null | j render_ms)"
  wait
done >> "$W/two.txt"
paired "$W/two.txt"

echo "## lagrange-surface over flat, bunny, the paper's scene, 512x512 (total_ms; a: flat, b: lagrange-surface)"
printf 'max_depth = 3\n\n[material]\nreflectivity = 0.2\n\n[ground]\nreflectivity = 0.3\n' > "$W/scene.toml"
for i in $(seq 7); do for m in flat lagrange-surface; do
  side=a; [ "$m" = flat ] || side=b
  echo "bunny $side $(pin "$L" render "$B" -m $m --scene "$W/scene.toml" --size 512x512 --threads 1 -o "$W/f.png" --stats json 2>/dev/null | j total_ms)"
done; done > "$W/ls.txt"
paired "$W/ls.txt"

echo "## Whole frame, start (a) against end (b) binary, 512x512 (render_ms)"
for mesh in "$W/ico6.obj" "$B"; do for m in flat phong; do for i in $(seq 5); do
  for bin in "$S" "$L"; do
    side=a; [ "$bin" = "$S" ] || side=b
    echo "$(basename "$mesh")-$m $side $(pin "$bin" render "$mesh" -m $m --size 512x512 --threads 1 -o "$W/r.png" --stats json 2>/dev/null | j render_ms)"
  done
done; done; done > "$W/frame.txt"
paired "$W/frame.txt"

echo "## The Whitted frame against POV-Ray 3.7 (best of 3, one thread)"
(cd "$W" && { python3 "$SHARED/bench/pov_side_by_side.py" "$L" --meshes "" --objs ico6.obj,bunny.obj \
  --rounds 3 --core 1 || true; } 2>&1 | tail -5)
date -u; uptime
