/* The closest-hit walk of the binary tree of icemelt.render.pathtracer.bvh in plain C,
 * one thread, on the tree and rays that `python benchmarks/bvh_traversal.py --dump DIR`
 * writes (the path tracer itself walks the 8-wide tree collapsed from it):
 *
 *     gcc -O3 -march=native -ffast-math -o /tmp/bvh_walk benchmarks/bvh_traversal.c -lm
 *     /tmp/bvh_walk DIR
 *
 * Same node records (64 bytes, both child boxes), same order (nearer child first,
 * far child pushed with its entry distance), same Moeller-Trumbore test. Prints the
 * best of 5 runs and how many distances differ from Taichi's (ref_t.bin) by > 1e-4.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define INF 3.0e38f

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
  void *buf = malloc(*bytes);
  if (fread(buf, 1, *bytes, f) != (size_t)*bytes) { perror(path); exit(1); }
  fclose(f);
  return buf;
}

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

static float closest(const Node *nodes, const float *tri, const float *o, const float *d) {
  float inv[3], o_inv[3], stack_t[64], best_t = INF;
  int stack[64], sp = 0, k = 0, best = -1;
  for (int c = 0; c < 3; c++) {
    float x = d[c];
    if (fabsf(x) < 1e-20f) x = x >= 0.f ? 1e-20f : -1e-20f;
    inv[c] = 1.f / x;
    o_inv[c] = o[c] * inv[c];
  }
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
      else if (sp < 64) { stack[sp] = b; stack_t[sp] = tb; sp++; }
    }
    while (k < 0 && sp > 0) {
      sp--;
      if (stack_t[sp] < best_t) k = stack[sp];
    }
  }
  return best >= 0 ? best_t : -1.f;
}

int main(int argc, char **argv) {
  const char *dir = argc > 1 ? argv[1] : ".";
  long nb, tb, ob, db, rb;
  const Node *nodes = load(dir, "nodes.bin", &nb);
  const float *tri = load(dir, "tri.bin", &tb), *o = load(dir, "o.bin", &ob);
  const float *d = load(dir, "d.bin", &db), *ref = load(dir, "ref_t.bin", &rb);
  int n = (int)(ob / 12);
  float *out = malloc(4 * (size_t)n);
  double best = 1e30;
  for (int rep = 0; rep < 5; rep++) {
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int r = 0; r < n; r++) out[r] = closest(nodes, tri, o + 3 * r, d + 3 * r);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double s = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
    if (s < best) best = s;
  }
  int bad = 0;
  for (int r = 0; r < n; r++) bad += fabsf(out[r] - ref[r]) > 1e-4f;
  printf("C closest hit, 1 thread: %.1f ms  %.2f M rays/s  (%d of %d distances differ)\n",
         1e3 * best, n / best / 1e6, bad, n);
  return 0;
}
