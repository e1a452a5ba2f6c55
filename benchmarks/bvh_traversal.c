/* The path tracer's closest-hit walk in plain scalar C, one thread, on the trees and
 * rays that `python benchmarks/bvh_traversal.py --dump DIR` writes:
 *
 *     gcc -O3 -march=native -ffast-math -o /tmp/bvh_walk benchmarks/bvh_traversal.c -lm
 *     /tmp/bvh_walk DIR
 *
 * Two walks, each timed best of 5 over all the rays:
 *
 *   8-wide tree (wide.bin): the tree the path tracer walks
 *     (icemelt/render/pathtracer/bvh_wide.py, traversal.py), with its rules: the root's
 *     own box first; a visit tests the node's 8 boxes and goes on to the nearest child
 *     hit, the others stay on the stack as one entry (their keys, entry distance bits
 *     with the lane in the low 3 bits, and the nearest key left); a pop takes the
 *     nearest child left of the top entry and drops an entry whose nearest child lies
 *     beyond the closest hit; a leaf block's up to 8 triangles are all tested
 *     (Moeller-Trumbore) and the nearest key wins. Written as scalar loops over the 8
 *     lanes (no intrinsics; the compiler may vectorise them). This is the
 *     like-for-like reference for Taichi's 8-wide timing.
 *   binary tree (nodes.bin, tri.bin): the SAH tree the wide one was collapsed from,
 *     64-byte records with both child boxes, nearer child first, the far one pushed
 *     with its entry distance, the same Moeller-Trumbore test. A different tree: it
 *     shows what the wide layout buys, not how C compares with Taichi.
 *
 * Prints the tree each timing walks, its node and leaf counts, and how many distances
 * differ from those of Taichi's 8-wide walk (ref_t.bin) by more than 1e-4.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define INF 3.0e38f
#define KEY_INF 0x7F7FFFFF /* key of a lane the ray misses: the largest finite f32 */
#define WIDTH 8
#define NODE_ROWS 8
#define BLOCK_ROWS 10
#define STACK_SIZE 64
#define REPEAT 5

typedef struct { float lo[3]; int ref; float hi[3]; int pad; } Child;
typedef struct { Child c[2]; } Node;

static void *load(const char *dir, const char *name, long *bytes) {
  char path[4096];
  snprintf(path, sizeof path, "%s/%s", dir, name);
  FILE *f = fopen(path, "rb");
  if (!f) { perror(path); exit(1); }
  fseek(f, 0, SEEK_END);
  *bytes = ftell(f);
  fseek(f, 0, SEEK_SET);
  void *buf = malloc(*bytes > 0 ? *bytes : 1);
  if (fread(buf, 1, *bytes, f) != (size_t)*bytes) { perror(path); exit(1); }
  fclose(f);
  return buf;
}

static inline int bits(float x) { int i; memcpy(&i, &x, sizeof i); return i; }
static inline float min_f(float a, float b) { return a < b ? a : b; }
static inline float max_f(float a, float b) { return a > b ? a : b; }

static void safe_inverse(const float *d, const float *o, float *inv, float *o_inv) {
  for (int c = 0; c < 3; c++) {
    float x = d[c];
    if (fabsf(x) < 1e-20f) x = x >= 0.f ? 1e-20f : -1e-20f;
    inv[c] = 1.f / x;
    o_inv[c] = o[c] * inv[c];
  }
}

/* ------------------------------------------------------------------ binary tree */

static inline float ray_box(const Child *c, const float *inv, const float *o_inv, float t_max) {
  float enter = 0.f, leave = t_max;
  for (int k = 0; k < 3; k++) {
    float a = c->lo[k] * inv[k] - o_inv[k], b = c->hi[k] * inv[k] - o_inv[k];
    float near = a < b ? a : b, far = a < b ? b : a;
    enter = near > enter ? near : enter;
    leave = far < leave ? far : leave;
  }
  return enter <= leave ? enter : INF;
}

static inline void leaf(const float *tri, int ref, const float *o, const float *d, int *best,
                        float *best_t) {
  int v = -ref - 1, first = v >> 3, count = (v & 7) + 1;
  for (int i = first; i < first + count; i++) {
    const float *p0 = tri + 9 * i, *e1 = p0 + 3, *e2 = p0 + 6;
    float p[3] = {d[1] * e2[2] - d[2] * e2[1], d[2] * e2[0] - d[0] * e2[2],
                  d[0] * e2[1] - d[1] * e2[0]};
    float det = e1[0] * p[0] + e1[1] * p[1] + e1[2] * p[2];
    if (fabsf(det) <= 1e-30f) continue;
    float inv = 1.f / det, s[3] = {o[0] - p0[0], o[1] - p0[1], o[2] - p0[2]};
    float u = (s[0] * p[0] + s[1] * p[1] + s[2] * p[2]) * inv;
    if (u < 0.f || u > 1.f) continue;
    float q[3] = {s[1] * e1[2] - s[2] * e1[1], s[2] * e1[0] - s[0] * e1[2],
                  s[0] * e1[1] - s[1] * e1[0]};
    float w = (d[0] * q[0] + d[1] * q[1] + d[2] * q[2]) * inv;
    if (w < 0.f || u + w > 1.f) continue;
    float t = (e2[0] * q[0] + e2[1] * q[1] + e2[2] * q[2]) * inv;
    if (t > 0.f && t < *best_t) { *best_t = t; *best = i; }
  }
}

static float closest_binary(const Node *nodes, const float *tri, const float *o, const float *d) {
  float inv[3], o_inv[3], stack_t[STACK_SIZE], best_t = INF;
  int stack[STACK_SIZE], sp = 0, k = 0, best = -1;
  safe_inverse(d, o, inv, o_inv);
  while (k >= 0) {
    const Node *n = nodes + k;
    float ta = ray_box(&n->c[0], inv, o_inv, best_t), tb = ray_box(&n->c[1], inv, o_inv, best_t);
    int a = n->c[0].ref, b = n->c[1].ref;
    if (tb < ta) { int x = a; a = b; b = x; float y = ta; ta = tb; tb = y; }
    k = -1;
    if (ta < INF) {
      if (a < 0) leaf(tri, a, o, d, &best, &best_t); else k = a;
    }
    if (tb < best_t) {
      if (b < 0) leaf(tri, b, o, d, &best, &best_t);
      else if (k < 0) k = b;
      else if (sp < STACK_SIZE) { stack[sp] = b; stack_t[sp] = tb; sp++; }
    }
    while (k < 0 && sp > 0) {
      sp--;
      if (stack_t[sp] < best_t) k = stack[sp];
    }
  }
  return best >= 0 ? best_t : -1.f;
}

/* ------------------------------------------------------------------ 8-wide tree */

/* A node's children not yet visited: their keys (KEY_INF once taken or missed), the
 * node, and the nearest key left (so an entry beyond the hit is dropped unread). */
typedef struct { int key[WIDTH]; int node; int next; } Entry;

static inline int min8(const int *k) {
  int m = k[0];
  for (int j = 1; j < WIDTH; j++) m = k[j] < m ? k[j] : m;
  return m;
}

/* Leaf block b: rows 0-2 corner 0, 3-5 edge 1, 6-8 edge 2 (x, y, z), row 9 the sorted
 * triangle index bits, one lane a triangle. */
static inline void wide_leaf(const float *blocks, int b, const float *o, const float *d,
                             int *best, float *best_t) {
  const float *r = blocks + (size_t)b * BLOCK_ROWS * WIDTH;
  int key[WIDTH];
  float tt[WIDTH];
  for (int j = 0; j < WIDTH; j++) {
    float v0x = r[0 * WIDTH + j], v0y = r[1 * WIDTH + j], v0z = r[2 * WIDTH + j];
    float e1x = r[3 * WIDTH + j], e1y = r[4 * WIDTH + j], e1z = r[5 * WIDTH + j];
    float e2x = r[6 * WIDTH + j], e2y = r[7 * WIDTH + j], e2z = r[8 * WIDTH + j];
    float px = d[1] * e2z - d[2] * e2y, py = d[2] * e2x - d[0] * e2z, pz = d[0] * e2y - d[1] * e2x;
    float det = e1x * px + e1y * py + e1z * pz;
    int live = fabsf(det) > 1e-30f;
    float inv = 1.f / (live ? det : 1.f);
    float sx = o[0] - v0x, sy = o[1] - v0y, sz = o[2] - v0z;
    float u = (sx * px + sy * py + sz * pz) * inv;
    float qx = sy * e1z - sz * e1y, qy = sz * e1x - sx * e1z, qz = sx * e1y - sy * e1x;
    float v = (d[0] * qx + d[1] * qy + d[2] * qz) * inv;
    float t = (e2x * qx + e2y * qy + e2z * qz) * inv;
    int ok = live & (u >= 0.f) & (v >= 0.f) & (u + v <= 1.f) & (t > 0.f) & (t < *best_t);
    key[j] = ok ? ((bits(t) & ~7) | j) : KEY_INF;
    tt[j] = t;
  }
  int near = min8(key);
  if (near != KEY_INF) {
    int lane = near & 7;
    *best = bits(r[9 * WIDTH + lane]);
    *best_t = tt[lane];
  }
}

/* Wide node k: rows lo x, hi x, lo y, hi y, lo z, hi z, child refs (i32 bits: >= 0 a
 * node, < 0 leaf block ~ref), own box (lo xyz, hi xyz), 8 lanes each. */
static float closest_wide(const float *nodes, const float *blocks, const float *o,
                          const float *d) {
  float inv[3], oi[3];
  safe_inverse(d, o, inv, oi);
  /* rows of the near and far planes of each axis, by the direction's sign */
  int nx = inv[0] >= 0.f ? 0 : 1, ny = inv[1] >= 0.f ? 2 : 3, nz = inv[2] >= 0.f ? 4 : 5;
  int fx = 1 - nx, fy = 5 - ny, fz = 9 - nz;
  const float *own = nodes + 7 * WIDTH;
  float t0x = own[0] * inv[0] - oi[0], t1x = own[3] * inv[0] - oi[0];
  float t0y = own[1] * inv[1] - oi[1], t1y = own[4] * inv[1] - oi[1];
  float t0z = own[2] * inv[2] - oi[2], t1z = own[5] * inv[2] - oi[2];
  float t_in = max_f(max_f(max_f(min_f(t0x, t1x), min_f(t0y, t1y)), min_f(t0z, t1z)), 0.f);
  float t_out = min_f(min_f(min_f(max_f(t0x, t1x), max_f(t0y, t1y)), max_f(t0z, t1z)), INF);
  if (!(t_in <= t_out)) return -1.f;
  Entry stack[STACK_SIZE];
  int sp = 0, k = 0, best = -1;
  float best_t = INF;
  for (;;) {
    int down = 0;
    if (k >= 0) {
      const float *n = nodes + (size_t)k * NODE_ROWS * WIDTH;
      const float *lx = n + nx * WIDTH, *ly = n + ny * WIDTH, *lz = n + nz * WIDTH;
      const float *hx = n + fx * WIDTH, *hy = n + fy * WIDTH, *hz = n + fz * WIDTH;
      int key[WIDTH];
      for (int j = 0; j < WIDTH; j++) {
        float a = max_f(max_f(lx[j] * inv[0] - oi[0], ly[j] * inv[1] - oi[1]),
                        max_f(lz[j] * inv[2] - oi[2], 0.f));
        float b = min_f(min_f(hx[j] * inv[0] - oi[0], hy[j] * inv[1] - oi[1]),
                        min_f(hz[j] * inv[2] - oi[2], best_t));
        key[j] = a <= b ? ((bits(a) & ~7) | j) : KEY_INF;
      }
      int near = min8(key);
      if (near != KEY_INF) {
        Entry *e = stack + sp;
        for (int j = 0; j < WIDTH; j++) e->key[j] = key[j] == near ? KEY_INF : key[j];
        e->node = k;
        e->next = min8(e->key);
        sp += e->next != KEY_INF;
        if (sp > STACK_SIZE - 1) sp = STACK_SIZE - 1;
        k = bits(n[6 * WIDTH + (near & 7)]);
        down = 1;
      }
    } else {
      wide_leaf(blocks, ~k, o, d, &best, &best_t);
    }
    if (!down) {
      int limit = bits(best_t), going = 0;
      while (sp > 0) {
        Entry *e = stack + --sp;
        if ((e->next & ~7) <= limit) {
          int lane = e->next & 7;
          k = bits(nodes[(size_t)e->node * NODE_ROWS * WIDTH + 6 * WIDTH + lane]);
          e->key[lane] = KEY_INF;
          e->next = min8(e->key);
          sp += (e->next & ~7) <= limit;
          going = 1;
          break;
        }
      }
      if (!going) break;
    }
  }
  return best >= 0 ? best_t : -1.f;
}

/* ------------------------------------------------------------------------ main */

typedef struct {
  const Node *bin;
  const float *tri, *wide, *blocks;
} Trees;

static double time_walk(int wide, const Trees *tr, const float *o, const float *d, int n,
                        float *out) {
  double best = 1e30;
  for (int rep = 0; rep < REPEAT; rep++) {
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    if (wide)
      for (int r = 0; r < n; r++) out[r] = closest_wide(tr->wide, tr->blocks, o + 3 * r, d + 3 * r);
    else
      for (int r = 0; r < n; r++) out[r] = closest_binary(tr->bin, tr->tri, o + 3 * r, d + 3 * r);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double s = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
    if (s < best) best = s;
  }
  return best;
}

static int differ(const float *a, const float *b, int n) {
  int bad = 0;
  for (int r = 0; r < n; r++) bad += !(fabsf(a[r] - b[r]) <= 1e-4f);
  return bad;
}

int main(int argc, char **argv) {
  const char *dir = argc > 1 ? argv[1] : ".";
  long nb, tb, ob, db, rb, wb;
  Trees tr;
  tr.bin = load(dir, "nodes.bin", &nb);
  tr.tri = load(dir, "tri.bin", &tb);
  const float *o = load(dir, "o.bin", &ob), *d = load(dir, "d.bin", &db);
  const float *ref = load(dir, "ref_t.bin", &rb);
  const char *w = load(dir, "wide.bin", &wb);
  int32_t hdr[7];
  if (wb < 32 || memcmp(w, "IMW8", 4) != 0) {
    fprintf(stderr, "%s/wide.bin: not a wide tree of bvh_traversal.py --dump\n", dir);
    return 1;
  }
  memcpy(hdr, w + 4, sizeof hdr);
  int n_wide = hdr[4], n_blocks = hdr[5], n_tri = hdr[6];
  if (hdr[0] != 1 || hdr[1] != WIDTH || hdr[2] != NODE_ROWS || hdr[3] != BLOCK_ROWS ||
      wb != 32 + 4L * WIDTH * ((long)n_wide * NODE_ROWS + (long)n_blocks * BLOCK_ROWS)) {
    fprintf(stderr, "%s/wide.bin: version %d, width %d, rows %d/%d or size %ld not those of "
            "this program (1, %d, %d/%d)\n", dir, hdr[0], hdr[1], hdr[2], hdr[3], wb, WIDTH,
            NODE_ROWS, BLOCK_ROWS);
    return 1;
  }
  float *wide = malloc(wb - 32); /* aligned copy of the rows */
  memcpy(wide, w + 32, wb - 32);
  tr.wide = wide;
  tr.blocks = wide + (size_t)n_wide * NODE_ROWS * WIDTH;
  int n = (int)(ob / 12), n_bin = (int)(nb / (long)sizeof(Node)), bin_leaves = 0;
  for (int k = 0; k < n_bin; k++) bin_leaves += (tr.bin[k].c[0].ref < 0) + (tr.bin[k].c[1].ref < 0);
  float *out = malloc(4 * (size_t)(n > 0 ? n : 1));
  printf("%d triangles, %d rays; distances compared with Taichi's 8-wide walk (ref_t.bin)\n",
         n_tri, n);
  double s = time_walk(1, &tr, o, d, n, out);
  printf("C closest hit, 8-wide tree (%d wide nodes, %d leaf blocks), 1 thread, best of %d: "
         "%.1f ms  %.2f M rays/s  (%d of %d distances differ by > 1e-4)\n", n_wide, n_blocks,
         REPEAT, 1e3 * s, n / s / 1e6, differ(out, ref, n), n);
  s = time_walk(0, &tr, o, d, n, out);
  printf("C closest hit, binary tree (%d nodes, %d leaves), 1 thread, best of %d: "
         "%.1f ms  %.2f M rays/s  (%d of %d distances differ by > 1e-4)\n", n_bin, bin_leaves,
         REPEAT, 1e3 * s, n / s / 1e6, differ(out, ref, n), n);
  return 0;
}
