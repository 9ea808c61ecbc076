/* Native LIDAR kernel for sim/lidar.py (FastLidar.scan, FastLidar.scan_many).
 *
 * Why it exists: the numpy caster is a fixed number of numpy calls on arrays of ~1000 ray-segment
 * pairs, so a scan costs call overhead, not arithmetic. This is the same computation as one
 * scalar loop.
 *
 * Why it returns the numpy caster's bits: every expression below mirrors, operation for
 * operation and in the same order, what sim/lidar.py computes with numpy element-wise ufuncs,
 * which are correctly rounded IEEE double operations, as are C's + - * / on a platform without
 * excess precision (x86-64 SSE2, AArch64). The build (sim/native/build.py) uses
 * -ffp-contract=off (no fused multiply-add) and no -ffast-math; do not add either.
 *  - rotation into the rover frame: (B_k - v_k) * c + (B_{k+4} - v_{k+4}) * s over the (8, N)
 *    block (rows ax, ay, bx, by, ay, -ax, by, -bx; v = x, y, x, y, y, -x, y, -x);
 *  - e = b - a, a x e = ax * ey - ay * ex;
 *  - ray windows from atan2 (libm; numpy's SIMD arctan2 may differ in the last bit, which can
 *    only move a window edge by the one spare ray on each side that can never be hit);
 *  - den = dx * ey - dy * ex, t = (a x e) / den, u = (ax * dy - ay * dx) / den,
 *    hit = u >= 0 && u <= 1 && t >= 0, minimum in numpy's order with numpy's minimum
 *    semantics ((a < b || a is NaN) ? a : b).
 * Anything changed here must keep tests/sim/test_sim_lidar_native.py (bit-for-bit against the
 * numpy path) passing.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

/* Must match _ARGS_FORMAT in sim/lidar.py: 8-byte fields only, pointers carried as uint64. */
typedef struct {
    /* per scan */
    double x, y, c, s;     /* pose; c, s are Python's math.cos / math.sin of the heading */
    uint64_t block;        /* const double[8][nblock] */
    int64_t nblock;
    uint64_t dyn;          /* const double[ndyn][4]: ax, ay, bx, by */
    int64_t ndyn;
    uint64_t boxes;        /* const double[nbox][4]: cx, cy, half_w, half_h */
    int64_t nbox;
    int64_t flags;         /* bit 0: closest-point range cull; bits 1-2: mode */
    /* per caster (and per rays_needed mask) */
    uint64_t mask;         /* const uint8_t[rays], mode 1 */
    uint64_t idx;          /* const int64_t[nidx], mode 2 */
    int64_t nidx;
    uint64_t cos_t;        /* const double[rays]: numpy's cos(k * step) */
    uint64_t sin_t;
    int64_t rays;
    uint64_t out;          /* double[rays] */
    double range_m, range_m2, inv_step;
} rl_args;

#define MODE_WINDOWS 0 /* every ray, each segment against the rays of its window */
#define MODE_MASKED 1  /* windows, only pairs of needed rays */
#define MODE_DENSE 2   /* every needed ray against every segment */

/* numpy.minimum for doubles */
static double np_min(double a, double b) { return (a < b || a != a) ? a : b; }

/* numpy.maximum for doubles */
static double np_max(double a, double b) { return (a > b || a != a) ? a : b; }

/* numpy.mod (npy_remainder) for doubles: Python's sign convention */
static double np_mod(double a, double b) {
    double mod = fmod(a, b);
    if (!b) {
        return mod;
    }
    if (mod) {
        if ((b < 0) != (mod < 0)) {
            mod += b;
        }
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

/* The original closest-point range cull: keep the segment when its closest point to the origin
 * is within range (NaN anywhere drops it). */
static int near_enough(double ax, double ay, double ex, double ey, double range_m2) {
    double t = -(ax * ex + ay * ey) / (ex * ex + ey * ey);
    t = np_min(np_max(t, 0.0), 1.0);
    double cx = ax + t * ex;
    double cy = ay + t * ey;
    return cx * cx + cy * cy < range_m2;
}

/* One ray (direction dx, dy) against one segment in the rover frame (start ax, ay; edge ex, ey;
 * axe = ax * ey - ay * ex): where it hits, *slot becomes the nearer of itself and the hit's range.
 * Each product is its own statement, as numpy evaluates the windowed arrays. */
static void ray_hit(double ax, double ay, double ex, double ey, double axe, double dx, double dy, double *slot) {
    double den = dx * ey;
    den -= dy * ex;
    double tt = axe / den;
    double num = ax * dy;
    num -= ay * dx;
    double uu = num / den;
    if (uu >= 0.0 && uu <= 1.0 && tt >= 0.0) {
        *slot = np_min(*slot, tt);
    }
}

/* Window of a segment: first ray index (floor of the lower endpoint angle, in rays) and count,
 * as in FastLidar._windows. Returns 0 when the window is not finite: numpy's np.repeat raises
 * ValueError there (a NaN count), and so does the caller (RL_BAD_WINDOW). */
static int window(double ia, double ib, double n, double *k0_out, int64_t *count_out) {
    double diff = ib - ia;
    diff += 0.5 * n;
    diff = np_mod(diff, n);
    diff -= 0.5 * n;
    double lo = diff >= 0.0 ? ia : ib;
    double k0 = floor(lo);
    double counts = ceil(fabs(diff) + lo);
    counts -= k0;
    counts += 1.0;
    if (!(counts >= 1.0 && counts <= 2.0 * n + 4.0) || !(fabs(k0) <= 4.0 * n)) {
        return 0;
    }
    *k0_out = k0;
    *count_out = (int64_t)counts;
    return 1;
}

#define RL_NO_MEMORY -1
#define RL_BAD_WINDOW -2 /* non-finite segment coordinates on the windowed path */

/* Row j of the scan's segment table (static block rows, then dynamic segments, then the four
   edges of each box), as the 8 numbers FastLidar's block holds. */
static inline void rl_segment_row(int64_t j, int64_t nblock, int64_t ndyn, const double *block, const double *dyn,
                                  const double *boxes, double b[8]) {
    if (j < nblock) {
        for (int r = 0; r < 8; r++) {
            b[r] = block[r * nblock + j];
        }
    } else if (j < nblock + ndyn) {
        const double *d = dyn + 4 * (j - nblock);
        b[0] = d[0], b[1] = d[1], b[2] = d[2], b[3] = d[3];
        b[4] = d[1], b[5] = -d[0], b[6] = d[3], b[7] = -d[2];
    } else {
        /* FastLidar._box_block: sign_c * centre + sign_h * half, edges counter-clockwise */
        static const double edge[4][4] = {{-1, -1, 1, -1}, {1, -1, 1, 1}, {1, 1, -1, 1}, {-1, 1, -1, -1}};
        int64_t q = j - nblock - ndyn;
        const double *box = boxes + 4 * (q / 4);
        const double *e = edge[q % 4];
        double cx = box[0], cy = box[1], hw = box[2], hh = box[3];
        b[0] = cx * 1.0 + hw * e[0];
        b[1] = cy * 1.0 + hh * e[1];
        b[2] = cx * 1.0 + hw * e[2];
        b[3] = cy * 1.0 + hh * e[3];
        b[4] = cy * 1.0 + hh * e[1];
        b[5] = cx * -1.0 + hw * -e[0];
        b[6] = cy * 1.0 + hh * e[3];
        b[7] = cx * -1.0 + hw * -e[2];
    }
}

/* Segment j in the rover's frame (ends ax, ay and bx, by, direction ex, ey: `f` in that order), or
   0 when `cull` finds it beyond the range. The scans of both kernels read their segments through this. */
static inline int rl_frame_segment(const rl_args *a, int64_t j, int64_t nblock, int64_t ndyn, const double *block,
                                   const double *dyn, const double *boxes, int cull, double f[6]) {
    const double x = a->x, y = a->y, c = a->c, s = a->s, mx = -x;
    double b[8];
    rl_segment_row(j, nblock, ndyn, block, dyn, boxes, b);
    double ax = (b[0] - x) * c + (b[4] - y) * s;
    double ay = (b[1] - y) * c + (b[5] - mx) * s;
    double bx = (b[2] - x) * c + (b[6] - y) * s;
    double by = (b[3] - y) * c + (b[7] - mx) * s;
    double ex = bx - ax;
    double ey = by - ay;
    if (cull && !near_enough(ax, ay, ex, ey, a->range_m2)) {
        return 0;
    }
    f[0] = ax, f[1] = ay, f[2] = bx, f[3] = by, f[4] = ex, f[5] = ey;
    return 1;
}

/* FastLidar.scan. Returns 0, RL_NO_MEMORY or RL_BAD_WINDOW. */
int rl_scan(const rl_args *a) {
    const int64_t n = a->rays;
    const double nd = (double)n;
    const int64_t nblock = a->nblock, ndyn = a->ndyn, nbox = a->nbox;
    const int64_t total = nblock + ndyn + 4 * nbox;
    const int cull = (int)(a->flags & 1);
    const int mode = (int)((a->flags >> 1) & 3);
    const double *block = (const double *)(uintptr_t)a->block;
    const double *dyn = (const double *)(uintptr_t)a->dyn;
    const double *boxes = (const double *)(uintptr_t)a->boxes;
    const double *cos_t = (const double *)(uintptr_t)a->cos_t;
    const double *sin_t = (const double *)(uintptr_t)a->sin_t;
    const double range_m = a->range_m;
    double *out = (double *)(uintptr_t)a->out;
    int64_t i, j, m = 0;

    for (i = 0; i < n; i++) {
        out[i] = range_m;
    }
    if (total == 0) {
        return 0;
    }
    /* rows ax, ay, ex, ey, a x e, ia, ib of the segments kept, in block order */
    double *F = (double *)malloc((size_t)(7 * total + 3 * n) * sizeof(double));
    if (F == NULL) {
        return RL_NO_MEMORY;
    }
    double *Fax = F, *Fay = F + total, *Fex = F + 2 * total, *Fey = F + 3 * total;
    double *Faxe = F + 4 * total, *Fia = F + 5 * total, *Fib = F + 6 * total;
    double *out3 = F + 7 * total;
    const int angles = mode != MODE_DENSE;

    for (j = 0; j < total; j++) {
        double f[6];
        if (!rl_frame_segment(a, j, nblock, ndyn, block, dyn, boxes, cull, f)) {
            continue;
        }
        double ax = f[0], ay = f[1], bx = f[2], by = f[3], ex = f[4], ey = f[5];
        Fax[m] = ax;
        Fay[m] = ay;
        Fex[m] = ex;
        Fey[m] = ey;
        Faxe[m] = ax * ey - ay * ex;
        if (angles) {
            Fia[m] = atan2(ay, ax) * a->inv_step;
            Fib[m] = atan2(by, bx) * a->inv_step;
        }
        m++;
    }

    if (mode == MODE_DENSE) {
        const int64_t *idx = (const int64_t *)(uintptr_t)a->idx;
        for (i = 0; i < a->nidx; i++) {
            int64_t k = idx[i];
            double dx = cos_t[k], dy = sin_t[k];
            double best = INFINITY;
            for (j = 0; j < m; j++) {
                double den = dx * Fey[j] - dy * Fex[j];
                double tt = Faxe[j] / den;
                double uu = (Fax[j] * dy - Fay[j] * dx) / den;
                best = np_min(best, (uu >= 0.0 && uu <= 1.0 && tt >= 0.0) ? tt : INFINITY);
            }
            /* + 0.0: a -0.0 tie becomes +0.0, as on the numpy path (whose SIMD min keeps either) */
            out[k] = np_min(best + 0.0, range_m);
        }
        free(F);
        return 0;
    }

    const uint8_t *mask = mode == MODE_MASKED ? (const uint8_t *)(uintptr_t)a->mask : NULL;
    for (i = 0; i < 3 * n; i++) {
        out3[i] = range_m;
    }
    for (j = 0; j < m; j++) {
        double k0;
        int64_t count;
        if (!window(Fia[j], Fib[j], nd, &k0, &count)) {
            free(F);
            return RL_BAD_WINDOW;
        }
        const double ax = Fax[j], ay = Fay[j], ex = Fex[j], ey = Fey[j], axe = Faxe[j];
        int64_t r3 = (int64_t)(k0 + nd); /* index into the tripled tables / outputs */
        for (int64_t w = 0; w < count; w++, r3++) {
            if (r3 < 0 || r3 >= 3 * n) {
                continue;
            }
            int64_t r = r3 >= 2 * n ? r3 - 2 * n : (r3 >= n ? r3 - n : r3);
            if (mask != NULL && !mask[r]) {
                continue;
            }
            ray_hit(ax, ay, ex, ey, axe, cos_t[r], sin_t[r], &out3[r3]);
        }
    }
    for (i = 0; i < n; i++) {
        out[i] = np_min(np_min(out3[i], out3[n + i]), out3[2 * n + i]);
    }
    free(F);
    return 0;
}

/* FastLidar.scan_many: P poses against every static segment plus the pose's dynamic segments,
 * the original closest-point cull, windows with a modulo; out is (P, rays). dyn_stride is 0
 * when every pose shares the same (ndyn, 4) dynamic segments, else 4 * ndyn. Returns 0 or
 * RL_BAD_WINDOW. */
int rl_scan_many(const double *poses_cs, int64_t count, const double *st, int64_t nst, const double *dyn,
                 int64_t ndyn, int64_t dyn_stride, const double *cos_t, const double *sin_t, int64_t rays,
                 double range_m, double range_m2, double inv_step, double *out) {
    const int64_t n = rays;
    const double nd = (double)n;
    for (int64_t p = 0; p < count; p++) {
        /* rows x, y, c, s (c, s: Python's math.cos / math.sin of theta) */
        const double x = poses_cs[4 * p], y = poses_cs[4 * p + 1];
        const double c = poses_cs[4 * p + 2], s = poses_cs[4 * p + 3];
        const double *dp = dyn + dyn_stride * p;
        double *o = out + n * p;
        for (int64_t i = 0; i < n; i++) {
            o[i] = range_m;
        }
        for (int64_t j = 0; j < nst + ndyn; j++) {
            const double *seg = j < nst ? st + 4 * j : dp + 4 * (j - nst);
            double px = seg[0] - x, py = seg[1] - y, qx = seg[2] - x, qy = seg[3] - y;
            double ax = c * px + s * py;
            double ay = c * py - s * px;
            double bx = c * qx + s * qy;
            double by = c * qy - s * qx;
            double ex = bx - ax;
            double ey = by - ay;
            if (!near_enough(ax, ay, ex, ey, range_m2)) {
                continue;
            }
            double ia = atan2(ay, ax) * inv_step;
            double ib = atan2(by, bx) * inv_step;
            double k0;
            int64_t cnt;
            if (!window(ia, ib, nd, &k0, &cnt)) { /* (culled segments are finite: never) */
                return RL_BAD_WINDOW;
            }
            double axe = ax * ey - ay * ex;
            int64_t k = (int64_t)k0;
            for (int64_t w = 0; w < cnt; w++) {
                int64_t r = (k + w) % n;
                if (r < 0) {
                    r += n;
                }
                ray_hit(ax, ay, ex, ey, axe, cos_t[r], sin_t[r], &o[r]);
            }
        }
    }
    return 0;
}

/* For the build check: the struct layout the Python side packs. */
int64_t rl_args_size(void) { return (int64_t)sizeof(rl_args); }
