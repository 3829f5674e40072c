/* Embree reference for `lagrt bench`: the same mesh, camera and ray counts, traced with
 * Embree's single-ray rtcIntersect1 on one thread, so lagrt's throughput can be read as a
 * ratio measured in one run on one machine (see compare.sh).
 *
 * Coherent rays: one per pixel centre, scanline order, pinhole camera with a 40 degree
 * vertical fov looking at the bounding-box centre from normalise(0.35, 0.45, 1), +y up, at
 * distance 1.05 r / sin(20 degrees), r the bounding-sphere radius about the box centre.
 * Incoherent rays: origins uniform on the sphere of radius 2r about the centre, aimed at
 * uniform points in the box (fixed seed). Median of 5 timed passes after a warm-up.
 *
 * Build: cc -O2 embree_bench.c -lembree3 -lm -o embree_bench
 * Usage: embree_bench MESH.obj coherent|incoherent WIDTH HEIGHT
 */
#include <embree3/rtcore.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static double now_ms(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}

static int cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

typedef struct { float x, y, z; } v3;
static v3 sub(v3 a, v3 b) { return (v3){a.x - b.x, a.y - b.y, a.z - b.z}; }
static v3 add(v3 a, v3 b) { return (v3){a.x + b.x, a.y + b.y, a.z + b.z}; }
static v3 mul(v3 a, float s) { return (v3){a.x * s, a.y * s, a.z * s}; }
static v3 cross(v3 a, v3 b) { return (v3){a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
static v3 norm(v3 a) { float l = sqrtf(a.x * a.x + a.y * a.y + a.z * a.z); return mul(a, 1.0f / l); }

/* splitmix64: a fixed-seed generator, so runs are reproducible. */
static uint64_t rng = 0x9E3779B97F4A7C15ull;
static float uniform(void) {
  uint64_t z = (rng += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return (float)((z >> 40) * (1.0 / 16777216.0));
}

int main(int argc, char **argv) {
  if (argc != 5) {
    fprintf(stderr, "usage: %s MESH.obj coherent|incoherent WIDTH HEIGHT\n", argv[0]);
    return 2;
  }
  FILE *f = fopen(argv[1], "r");
  if (!f) { perror(argv[1]); return 1; }
  size_t nv = 0, nt = 0, cv = 1024, ct = 1024;
  float *vs = malloc(cv * 3 * sizeof(float));
  unsigned *ts = malloc(ct * 3 * sizeof(unsigned));
  char line[4096];
  while (fgets(line, sizeof line, f)) {
    if (line[0] == 'v' && line[1] == ' ') {
      if (nv == cv) vs = realloc(vs, (cv *= 2) * 3 * sizeof(float));
      double x, y, z;
      sscanf(line + 2, "%lf %lf %lf", &x, &y, &z);
      vs[3 * nv] = x, vs[3 * nv + 1] = y, vs[3 * nv + 2] = z;
      nv++;
    } else if (line[0] == 'f' && line[1] == ' ') {
      /* Fan-triangulate polygons, as lagrt does. */
      long idx[64];
      int n = 0;
      char *p = line + 1;
      while (n < 64) {
        char *end;
        long i = strtol(p, &end, 10);
        if (end == p) break;
        idx[n++] = i < 0 ? (long)nv + i : i - 1;
        p = end;
        while (*p && *p != ' ' && *p != '\t' && *p != '\n') p++;
      }
      for (int k = 1; k + 1 < n; k++) {
        if (nt == ct) ts = realloc(ts, (ct *= 2) * 3 * sizeof(unsigned));
        ts[3 * nt] = idx[0], ts[3 * nt + 1] = idx[k], ts[3 * nt + 2] = idx[k + 1];
        nt++;
      }
    }
  }
  fclose(f);
  int coherent = strcmp(argv[2], "coherent") == 0;
  int w = atoi(argv[3]), h = atoi(argv[4]);

  RTCDevice dev = rtcNewDevice("threads=1");
  double b0 = now_ms();
  RTCScene scene = rtcNewScene(dev);
  RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
  float *vb = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), nv);
  unsigned *ib = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned), nt);
  memcpy(vb, vs, nv * 3 * sizeof(float));
  memcpy(ib, ts, nt * 3 * sizeof(unsigned));
  rtcCommitGeometry(g);
  rtcAttachGeometry(scene, g);
  rtcReleaseGeometry(g);
  rtcCommitScene(scene);
  double build_ms = now_ms() - b0;

  v3 lo = {INFINITY, INFINITY, INFINITY}, hi = {-INFINITY, -INFINITY, -INFINITY};
  for (size_t i = 0; i < nv; i++) {
    v3 p = {vs[3 * i], vs[3 * i + 1], vs[3 * i + 2]};
    lo = (v3){fminf(lo.x, p.x), fminf(lo.y, p.y), fminf(lo.z, p.z)};
    hi = (v3){fmaxf(hi.x, p.x), fmaxf(hi.y, p.y), fmaxf(hi.z, p.z)};
  }
  v3 c = mul(add(lo, hi), 0.5f);
  v3 ext = sub(hi, lo);
  float r = 0.5f * sqrtf(ext.x * ext.x + ext.y * ext.y + ext.z * ext.z);
  size_t n = (size_t)w * h;
  float *rays = malloc(n * 6 * sizeof(float));
  if (coherent) {
    float half = 20.0f * (float)M_PI / 180.0f;
    v3 eye = add(c, mul(norm((v3){0.35f, 0.45f, 1.0f}), 1.05f * r / sinf(half)));
    v3 fwd = norm(sub(c, eye));
    v3 right = norm(cross(fwd, (v3){0, 1, 0}));
    v3 up = cross(right, fwd);
    float t = tanf(half), aspect = (float)w / h;
    for (int y = 0; y < h; y++)
      for (int x = 0; x < w; x++) {
        float sx = 2.0f * (x + 0.5f) / w - 1.0f, sy = 1.0f - 2.0f * (y + 0.5f) / h;
        v3 d = norm(add(fwd, add(mul(right, sx * t * aspect), mul(up, sy * t))));
        float *ry = rays + 6 * ((size_t)y * w + x);
        ry[0] = eye.x, ry[1] = eye.y, ry[2] = eye.z, ry[3] = d.x, ry[4] = d.y, ry[5] = d.z;
      }
  } else {
    for (size_t i = 0; i < n; i++) {
      float z = 2.0f * uniform() - 1.0f, phi = 2.0f * (float)M_PI * uniform();
      float s = sqrtf(fmaxf(0.0f, 1.0f - z * z));
      v3 o = add(c, mul((v3){s * cosf(phi), s * sinf(phi), z}, 2.0f * r));
      v3 tgt = {lo.x + ext.x * uniform(), lo.y + ext.y * uniform(), lo.z + ext.z * uniform()};
      v3 d = norm(sub(tgt, o));
      float *ry = rays + 6 * i;
      ry[0] = o.x, ry[1] = o.y, ry[2] = o.z, ry[3] = d.x, ry[4] = d.y, ry[5] = d.z;
    }
  }
  struct RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  double times[6];
  size_t hits = 0;
  for (int pass = 0; pass < 6; pass++) {
    hits = 0;
    double t0 = now_ms();
    for (size_t i = 0; i < n; i++) {
      const float *ry = rays + 6 * i;
      struct RTCRayHit rh;
      rh.ray.org_x = ry[0], rh.ray.org_y = ry[1], rh.ray.org_z = ry[2];
      rh.ray.dir_x = ry[3], rh.ray.dir_y = ry[4], rh.ray.dir_z = ry[5];
      rh.ray.tnear = 0.0f, rh.ray.tfar = INFINITY, rh.ray.time = 0.0f;
      rh.ray.mask = -1, rh.ray.id = 0, rh.ray.flags = 0;
      rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
      rtcIntersect1(scene, &ctx, &rh);
      hits += rh.hit.geomID != RTC_INVALID_GEOMETRY_ID;
    }
    times[pass] = now_ms() - t0;
  }
  qsort(times + 1, 5, sizeof(double), cmp_double);
  double mrays = n / (times[3] * 1e3);
  printf("{\"engine\":\"embree3-rtcIntersect1\",\"mesh\":\"%s\",\"rays_kind\":\"%s\",\"triangles\":%zu,"
         "\"rays\":%zu,\"hits\":%zu,\"mrays_per_s\":%.3f,\"bvh_build_ms\":%.3f}\n",
         argv[1], argv[2], nt, n, hits, mrays, build_ms);
  rtcReleaseScene(scene);
  rtcReleaseDevice(dev);
  return 0;
}
