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
# Run it on an otherwise idle machine; it took 2-3 minutes on 2026-12-18 (AMD EPYC, two cores).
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
# Run a command with its JSON to a file, then read KEYS from it. A reader in a pipe starts
# with the command and takes a CPU while it runs (python's start-up is about as long as a
# 512x512 frame), which a two-thread frame then shares with it.
jrun() { local keys=$1; shift; : > "$W/run.json"; "$@" > "$W/run.json" 2> "$W/run.err"; j $keys < "$W/run.json"; }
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
# Embree's packets, from copies of the harness's native program built as it builds its own:
# - embree16: rtcIntersect16 on 4x4 tiles, the harness's packet mode, with three changes.
#   The valid mask gets the 64-byte alignment Embree requires. stdout is flushed before
#   rtcReleaseScene, which often crashed after the figures were printed (a pipe then never
#   got them). And it runs where Embree has no native 16-wide packets (a CPU without
#   AVX-512), which the harness refuses: Embree then traces a 16-ray packet as smaller
#   ones, and the section's last line says so (NATIVE_RAY16_SUPPORTED, on stderr).
# - embree8: rtcIntersect8 on 4x2 tiles, Embree's native packet on AVX2.
# Some runs still crash: a round is then retried, up to three times, and the row counts it.
python3 - "$SHARED/bench/native/embree_native.c" "$W" <<'PY'
import sys
src, w = open(sys.argv[1]).read(), sys.argv[2]
def patch(s, pairs):
    for old, new in pairs:
        assert s.count(old) == 1, old
        s = s.replace(old, new)
    return s
p16 = patch(src, [
    ('int valid[16];', 'int valid[16] __attribute__((aligned(64)));'),
    ('  rtcReleaseScene(scene);\n  rtcReleaseDevice',
     '  fflush(stdout);\n  rtcReleaseScene(scene);\n  rtcReleaseDevice'),
    ('if (pw > 0 && !ray16) { fprintf(stderr, "ray packets (16) not supported by this Embree build\\n"); return 3; }',
     'fprintf(stderr, "native_ray16 %ld\\n", ray16);'),
])
p8 = patch(p16, [
    ('struct RTCRayHit16 rh', 'struct RTCRayHit8 rh'),
    ('int valid[16] __attribute__((aligned(64)));', 'int valid[8] __attribute__((aligned(32)));'),
    ('for (int j = 0; j < 16; j++) valid[j] = -1;', 'for (int j = 0; j < 8; j++) valid[j] = -1;'),
    ('tiles = tiles_x * (H / 4);', 'tiles = tiles_x * (H / 2);'),
    ('for (int j = 0; j < 16; j++) {\n            long i = (ty * 4 + j / 4)',
     'for (int j = 0; j < 8; j++) {\n            long i = (ty * 2 + j / 4)'),
    ('rtcIntersect16(valid, scene, &rh, &args);', 'rtcIntersect8(valid, scene, &rh, &args);'),
    ('for (int j = 0; j < 16; j++) prim[(ty * 4 + j / 4)', 'for (int j = 0; j < 8; j++) prim[(ty * 2 + j / 4)'),
    ('"rtcIntersect16 (4x4 tiles, coherent flag)"', '"rtcIntersect8 (4x2 tiles, coherent flag)"'),
])
open(f'{w}/embree16.c', 'w').write(p16)
open(f'{w}/embree8.c', 'w').write(p8)
PY
LIBDIR=$(python3 -c "import embreex, os; print(os.path.realpath(os.path.join(os.path.dirname(embreex.__file__), '..', 'embreex.libs')))")
LIB=$(basename "$(ls "$LIBDIR"/libembree4*.so* | head -1)")
for k in 16 8; do
  gcc -O2 -fopenmp -I"$SHARED/bench/native/include" "$W/embree$k.c" -o "$W/embree$k" \
    -L"$LIBDIR" -l:"$LIB" -Wl,-rpath,"$LIBDIR"
done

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

echo "## Packets: Embree's rtcIntersect16 (4x4 tiles) and rtcIntersect8 (4x2) against lagrt's 4x4 (Mrays/s, hits)"
# One round of Embree's packets of width $1 on mesh $2: its rate and hits, retried up to
# three times where it crashes.
embree_packets() {
  local try out
  for try in 1 2 3; do
    if out=$(pin "$W/embree$1" "$W/$2.obj" "$W/rays/${2}_coherent.bin" 1 3 1 1024 2>"$W/e$1.err"); then
      echo "$out" | python3 -c "
import json, sys
d = json.load(sys.stdin)
print(d['mrays_per_s']['median'], round(d['hit_fraction'] * d['rays']), 'after $((try - 1)) crashes')"
      return
    fi
  done
  echo "crashed 3 times"
}
for m in ico6 bunny; do for i in 1 2 3; do
  for k in 16 8; do echo "$m embree$k $(embree_packets $k $m)"; done
  for bin in "$S" "$L"; do
    echo "$m $(label "$bin") $(jrun "mrays_per_s hits" pin "$bin" bench "$W/$m.obj" --rays packet --threads 1 --stats json)"
  done
done; done
echo "Embree's $(grep -h native_ray16 "$W/e16.err" | head -1) (0: rtcIntersect16 split into smaller packets on this CPU)"

echo "## BVH build on one thread: Embree's build + commit against lagrt's (ms, min / median of 7 rounds)"
for m in ico6 bunny; do
  head -c 24000 "$W/rays/${m}_coherent.bin" > "$W/$m-few.bin"
  for i in $(seq 7); do
    echo "$m embree $(pin "$E" "$W/$m.obj" "$W/$m-few.bin" 1 3 1 > "$W/run.json"; python3 -c "import json,sys; print(json.load(sys.stdin)['build_commit_s']['median'] * 1e3)" < "$W/run.json")"
    for bin in "$S" "$L"; do
      echo "$m $(label "$bin") $(jrun "bvh_build_ms" pin "$bin" bench "$W/$m.obj" --rays-file "$W/$m-few.bin" --threads 1 --stats json)"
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
  echo "$(label "$bin") $side $(jrun "prepare_ms" pin "$bin" render builtin:icosphere:7 -m $m --size 8x8 --threads 1 -o "$W/p.png" --stats json)"
done; done; done > "$W/prep.txt"
paired "$W/prep.txt"

echo "## Frame: lagrange-quadratic over flat, 512x512 (render_ms; a: flat, b: lagrange-quadratic)"
for mesh in "$B" builtin:uv-sphere:48x24; do for i in $(seq 9); do for m in flat lagrange-quadratic; do
  side=a; [ "$m" = flat ] || side=b
  echo "$(basename "$mesh") $side $(jrun "render_ms" pin "$L" render "$mesh" -m $m --size 512x512 --threads 1 -o "$W/b.png" --stats json)"
done; done; done > "$W/lq.txt"
paired "$W/lq.txt"

echo "## Two threads against one (a: 2 threads, b: 1 thread; b/a is the speed-up)"
for i in $(seq 5); do for t in 2 1; do
  side=a; [ $t = 2 ] || side=b
  echo "bench-bunny-coherent $side $("$L" bench "$B" --rays coherent --threads $t --stats json > "$W/run.json"; python3 -c "import json,sys; print(1 / json.load(sys.stdin)['mrays_per_s'])" < "$W/run.json")"
done; done > "$W/two.txt"
: > "$W/use.txt"
for i in $(seq 11); do for bin in "$S" "$L"; do for t in 2 1; do
  side=a; [ $t = 2 ] || side=b
  echo "frame-bunny-512-$(label "$bin") $side $(jrun "render_ms" "$bin" render "$B" -m flat --size 512x512 --threads $t -o "$W/e.png" --stats json)"
  # The summary line's thread use (binaries that print it): "on bands B % ..., on a CPU C %".
  sed -n "s/.*($t threads\{0,1\} on bands \([0-9]*\) % of the render, on a CPU \([0-9]*\) % of that).*/$(label "$bin") $t \1 \2/p" "$W/run.err" >> "$W/use.txt"
done; done; done >> "$W/two.txt"
# How much the two cores slow each other down with no sharing in lagrt at all: the
# one-thread frame alone on core 1 (a) against the same frame on core 1 while a second
# process renders frames on core 0 without a pause (b), started before and stopped after
# it (one long frame there was over before the measured one began on a fast machine).
# Near 1 when the cores are independent; what the machine gives two threads of this
# frame at best is about 2 / (b/a).
for i in $(seq 7); do
  echo "frame-bunny-512-core1 a $(jrun "render_ms" pin "$L" render "$B" -m flat --size 512x512 --threads 1 -o "$W/e1.png" --stats json)"
  (
    trap 'kill "$frame" 2>/dev/null; exit 0' TERM
    while :; do
      taskset -c 0 "$L" render "$B" -m flat --size 1024x1024 --threads 1 -o "$W/e0.png" >/dev/null 2>&1 &
      frame=$!
      wait "$frame"
    done
  ) &
  busy=$!
  sleep 0.3
  echo "frame-bunny-512-core1 b $(jrun "render_ms" pin "$L" render "$B" -m flat --size 512x512 --threads 1 -o "$W/e1.png" --stats json)"
  kill "$busy"; wait "$busy" 2>/dev/null || true
done >> "$W/two.txt"
paired "$W/two.txt"
# Where two threads' time went (see `ThreadUse`): on bands near 100 % and on a CPU well
# below it is a machine that kept runnable threads off its CPUs; both near 100 % with a
# speed-up short of 2 is each thread running slower beside the other.
python3 - "$W/use.txt" <<'PY'
import sys, statistics as st
rows = [l.split() for l in open(sys.argv[1])]
for who in dict.fromkeys(r[0] for r in rows):
    for t in ("1", "2"):
        r = [x for x in rows if x[0] == who and x[1] == t]
        if r:
            print(f"thread use, frame-bunny-512-{who}, {t} thread(s), {len(r)} frames: on bands "
                  f"{st.median(float(x[2]) for x in r):.0f} %, on a CPU {st.median(float(x[3]) for x in r):.0f} % "
                  f"of that (least {min(float(x[3]) for x in r):.0f} %)")
PY

echo "## lagrange-surface over flat, bunny, the paper's scene, 512x512 (total_ms; a: flat, b: lagrange-surface)"
printf 'max_depth = 3\n\n[material]\nreflectivity = 0.2\n\n[ground]\nreflectivity = 0.3\n' > "$W/scene.toml"
for i in $(seq 7); do for m in flat lagrange-surface; do
  side=a; [ "$m" = flat ] || side=b
  echo "bunny $side $(jrun "total_ms" pin "$L" render "$B" -m $m --scene "$W/scene.toml" --size 512x512 --threads 1 -o "$W/f.png" --stats json)"
done; done > "$W/ls.txt"
paired "$W/ls.txt"

echo "## Whole frame, start (a) against end (b) binary, 512x512 (render_ms)"
for mesh in "$W/ico6.obj" "$B" builtin:uv-sphere:48x24; do
  for m in flat phong lagrange-quadratic; do for i in $(seq 5); do for side in a b; do
    bin=$S; [ $side = a ] || bin=$L
    echo "$(basename "$mesh")-$m $side $(jrun "render_ms" pin "$bin" render "$mesh" -m $m --size 512x512 --threads 1 -o "$W/r.png" --stats json)"
  done; done; done
done > "$W/frame.txt"
paired "$W/frame.txt"

echo "## The Whitted frame against POV-Ray 3.7 (best of 3, one thread)"
(cd "$W" && { python3 "$SHARED/bench/pov_side_by_side.py" "$L" --meshes "" --objs ico6.obj,bunny.obj \
  --rounds 3 --core 1 || true; } 2>&1 | tail -5)
date -u; uptime
