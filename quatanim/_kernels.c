/* Compiled kernels for error-bounded key placement; the math is in quatanim/_certify.py.
 *
 * Conventions: quaternions are (x, y, z, w), unit, consecutive source keys sign-continuous
 * (dot >= 0). A source ("proxy") is breakpoints s[n], values p[n][width] and, for
 * rotations, per segment the constant spatial angular velocity w[n-1][3] (rad/s), so that
 * q_ref(t) = exp(1/2 (t - s[k]) w[k]) (x) p[k] on segment k. Angles are radians, times
 * seconds. Every entry point releases the GIL while it computes.
 *
 * Arrays arrive through the buffer protocol as C-contiguous float64 (the Python wrappers in
 * _certify.py guarantee it); sizes are checked here against each other.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Inlined even where the compiler would not (the series products of linear_trial: a call
 * per product cost 7% of the greedy's instructions). */
#if defined(__GNUC__) || defined(__clang__)
#define ALWAYS_INLINE __attribute__((always_inline))
#else
#define ALWAYS_INLINE
#endif

typedef struct {
    double x, y, z, w;
} Quat;

typedef struct {
    double x, y, z;
} Vec3;

typedef struct {
    const double *s; /* (n,) breakpoint times */
    const double *p; /* (n, width) values */
    const double *w; /* (n-1, 3) rotation rates, or NULL for vectors */
    Py_ssize_t n;
    Py_ssize_t width;
} Source;

enum { ROTATION = 0, VECTOR = 1 };

/* What the greedy and certifiers need besides the source. */
typedef struct {
    int kind;
    int nlerp;
    int mode;              /* vectors: 0 Euclidean, 1 max relative, 2 max absolute */
    int fit;               /* rotations: shift keys off the curve (see candidate) */
    double fit_shift;      /* ... by this fraction of the on-curve chord's largest miss */
    int lookahead;         /* rotations: try LOOKAHEAD_SHIFTS per key (see greedy) */
    int bisect_steps;
    double max_step;       /* rad; +inf for none */
    const double *nlerp_table; /* 181 entries (rad), index = whole degrees */
    double *scratch;       /* 4 * width doubles for vector evaluation */
    /* How keys are stored (see "-- key storage" below): the value codec, its bits
     * (VALUE_QUAT) or per-component steps (VALUE_EXP, powers of two), and the time lattice
     * (seconds, a power of two; 0 for any float32 time). */
    int vcodec;
    int vbits;
    const double *vstep;
    double tstep;
    double tsnap; /* > 0: each key time the coarsest dyadic within this share of its segment */
    double *rounding; /* when set, how far storage moved the proposed value (take_rounding) */
    struct Work *work; /* the greedy's scratch (see Work), or NULL */
    int linear;        /* the greedy's searches try keys by linear_trial (see there) */
} Config;

/* A piece that a decide-mode certification (certify_decide) accepted by the convex bound,
 * without its branch-and-bound value: what computing that value later needs. */
typedef struct {
    Py_ssize_t k, index; /* source segment; position among the segment's pieces */
    double t0, e0, t1, e1, d;
} Pending;

/* One decide-mode certification of an output segment that passed with pieces pending. */
typedef struct {
    Pending *p;
    Py_ssize_t count, cap;
    double ta, ox, oy, oz, inner, extra;
    Quat qa;
    double worst, where; /* the largest value among the pieces not pending, and where */
    Py_ssize_t worst_index;
} Trial;

/* Source keys a linearized trial may span (past the segment of its start). */
#define LINEAR_SPAN 48

/* Scratch of one greedy call (never shared between threads): the two trials (the one being
 * certified, and the last one that passed with pieces pending), the source value at the
 * current key's time (every trial from that key needs it), the proposed value before
 * storage (for its rounding), and constants of the step limit. */
typedef struct Work {
    Trial trial[2];
    Trial *cur, *kept;
    int memo_ok;
    double memo_t;
    Py_ssize_t memo_k;
    Quat memo_src;
    int start_ok; /* start_e: the error at the key time memo_t of the key start_q */
    Quat start_q;
    double start_e;
    int end_ok; /* end_src: the source at the last proposed key time end_t (segment end_k) */
    double end_t;
    Py_ssize_t end_k;
    Quat end_src;
    Quat pre;
    double cos_half_step;  /* cos(max_step / 2) */
    double cos_half_limit; /* cos(max_step / 2 - STEP_MARGIN) */
    /* linear_trial's frame for the segment from (lin_t, lin_qa): the rotation vectors of
     * source keys lin_k0 .. lin_k0 + lin_have - 1 and of the key lin_qa, relative to the
     * source at lin_t (lin_a), and of the key's rotation relative to each source key. */
    double lin_reach2; /* the square of linear_reach(tol) */
    int lin_ok;
    double lin_t;
    double lin_qa[4];
    Quat lin_a;
    Py_ssize_t lin_k0, lin_have;
    Vec3 lin_xqa;
    Vec3 lin_x[LINEAR_SPAN + 1];
    Vec3 lin_z[LINEAR_SPAN + 1]; /* E(lin_z[i]) = E(lin_xqa) E(-lin_x[i]) */
    double lin_z2[LINEAR_SPAN + 1]; /* |lin_z[i]|^2 */
    Vec3 lin_passed; /* the value of the last linearized trial that passed */
} Work;

/* Value codecs: how a key value is stored, and so what a player decodes. Keys of the
 * greedy and the certifiers are held as the codec's integer codes (as doubles), except
 * VALUE_FLOAT32 whose keys are the float32 values themselves (normalized for rotations). */
enum {
    VALUE_FLOAT32 = 0,
    VALUE_SNORM16 = 1, /* c / 32767 (rotations, weights) */
    VALUE_SNORM8 = 2,  /* c / 127 */
    VALUE_QUAT = 3,    /* meshopt QUATERNION filter at vbits, decoded to 4 x snorm16 */
    VALUE_EXP = 4,     /* meshopt EXPONENTIAL filter: m * vstep[c] */
    VALUE_UNORM16 = 5, /* c / 65535 (weights) */
    VALUE_UNORM8 = 6,  /* c / 255 */
};

/* Fraction of the on-curve chord's largest miss by which a fitted key moves off the curve:
 * for steady curvature, half puts the error band on both sides of the curve. */
static const double FIT_SHIFT = 0.5;
/* The fits the lookahead search tries at each key. */
static const double LOOKAHEAD_SHIFTS[] = {0.0, 0.2, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2, 1.5};
#define N_LOOKAHEAD (sizeof(LOOKAHEAD_SHIFTS) / sizeof(LOOKAHEAD_SHIFTS[0]))
/* Margin (rad) kept below max_step when a key is pulled back: covers float32 storage. */
static const double STEP_MARGIN = 4e-6;

/* -- quaternion scalars ------------------------------------------------------------------ */
static inline Quat qmul(Quat a, Quat b) {
    Quat r;
    r.x = a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y;
    r.y = a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x;
    r.z = a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w;
    r.w = a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z;
    return r;
}

static inline Quat qconj(Quat a) {
    Quat r = {-a.x, -a.y, -a.z, a.w};
    return r;
}

static inline double qdot(Quat a, Quat b) { return a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w; }

/* exp(1/2 dt v) (x) q for a rotation-vector rate v (rad/s). */
static inline Quat exp_apply(double vx, double vy, double vz, double dt, Quat q) {
    double hx = 0.5 * dt * vx, hy = 0.5 * dt * vy, hz = 0.5 * dt * vz;
    double h2 = hx * hx + hy * hy + hz * hz;
    double c, sc;
    if (h2 < 2.5e-3) {
        /* Half angle below 0.05 rad (short pieces, the usual case): Taylor series of cos
         * and sinc, truncation error below 1e-16 (reciprocal constants: no divisions in
         * the innermost loops). */
        c = 1.0 - h2 * (1.0 / 2) *
                      (1.0 - h2 * (1.0 / 12) * (1.0 - h2 * (1.0 / 30) * (1.0 - h2 * (1.0 / 56))));
        sc = 1.0 - h2 * (1.0 / 6) *
                       (1.0 - h2 * (1.0 / 20) * (1.0 - h2 * (1.0 / 42) * (1.0 - h2 * (1.0 / 72))));
    } else {
        double half = sqrt(h2);
        c = cos(half);
        sc = sin(half) / half;
    }
    Quat e = {sc * hx, sc * hy, sc * hz, c};
    return qmul(e, q);
}

/* atan(t) / t for t = sqrt(t2) below 0.05 (small rotations, the usual case), by its series:
 * relative error below t^10 / 11, no trigonometry. */
static inline double atan_ratio(double t2) {
    return 1.0 - t2 * (1.0 / 3 - t2 * (0.2 - t2 * (1.0 / 7 - t2 * (1.0 / 9))));
}

/* Rotation angle between two unit quaternions: 2 atan2(|vec(a* b)|, |w(a* b)|). */
static inline double angle_between(Quat a, Quat b) {
    Quat r = qmul(qconj(a), b);
    double v = sqrt(r.x * r.x + r.y * r.y + r.z * r.z);
    double w = fabs(r.w);
    if (v < 0.05 * w) {
        double t = v / w; /* (small angles: atan_ratio) */
        return 2.0 * t * atan_ratio(t * t);
    }
    return 2.0 * atan2(v, w);
}

/* Spatial angular velocity (rad/s) taking a to b in dt along the shortest arc; returns the
 * angle. */
static inline Quat rate_parts(Quat a, Quat b, double *vn) {
    Quat r = qmul(b, qconj(a));
    if (r.w < 0) {
        r.x = -r.x;
        r.y = -r.y;
        r.z = -r.z;
        r.w = -r.w;
    }
    *vn = sqrt(r.x * r.x + r.y * r.y + r.z * r.z);
    return r;
}

/* rate's result from rate_parts' r and vn. */
static inline double rate_of(Quat r, double vn, double dt, double *ox, double *oy, double *oz) {
    double angle, scale;
    if (vn < 0.05 * r.w) {
        /* Small steps (dense sources: the usual case): 2 atan(t) / vn, t = vn / w. */
        const double t = vn / r.w;
        const double per_vn = 2.0 / r.w * atan_ratio(t * t);
        angle = per_vn * vn;
        scale = per_vn / dt;
    } else {
        angle = 2.0 * atan2(vn, r.w);
        scale = vn > 1e-12 ? angle / vn / dt : 2.0 / dt;
    }
    *ox = r.x * scale;
    *oy = r.y * scale;
    *oz = r.z * scale;
    return angle;
}

static inline double rate(Quat a, Quat b, double dt, double *ox, double *oy, double *oz) {
    double vn;
    Quat r = rate_parts(a, b, &vn);
    return rate_of(r, vn, dt, ox, oy, oz);
}

static inline Quat load_q(const double *q) {
    Quat r = {q[0], q[1], q[2], q[3]};
    return r;
}

static inline Quat src_q(const Source *S, Py_ssize_t k) { return load_q(S->p + 4 * k); }

/* Index k with s[k] <= t < s[k+1] (clamped to [0, n-2]), searching from hint. */
static inline Py_ssize_t seg_of(const Source *S, double t, Py_ssize_t hint) {
    Py_ssize_t k = hint < 0 ? 0 : hint;
    if (k > S->n - 2) k = S->n - 2 > 0 ? S->n - 2 : 0;
    while (k > 0 && S->s[k] > t) k--;
    while (k < S->n - 2 && S->s[k + 1] <= t) k++;
    return k;
}

static inline Quat ref_at(const Source *S, double t, Py_ssize_t k) {
    if (S->n == 1) return src_q(S, 0);
    const double *w = S->w + 3 * k;
    return exp_apply(w[0], w[1], w[2], t - S->s[k], src_q(S, k));
}

/* The source at t (and its segment, into *kout when given): every trial from one key asks
 * for the same t, so the last one is kept in the work area. seg_of's answer does not depend
 * on its hint, so the value is the one ref_at(S, t, seg_of(S, t, hint)) gives. */
static inline Quat src_at(const Source *S, const Config *C, double t, Py_ssize_t hint,
                          Py_ssize_t *kout) {
    struct Work *W = C ? C->work : NULL;
    if (W && W->memo_ok && memcmp(&W->memo_t, &t, sizeof t) == 0) {
        if (kout) *kout = W->memo_k;
        return W->memo_src;
    }
    Py_ssize_t k = seg_of(S, t, hint);
    Quat q = ref_at(S, t, k);
    if (W) {
        W->memo_ok = 1;
        W->memo_t = t;
        W->memo_k = k;
        W->memo_src = q;
        W->start_ok = 0;
    }
    if (kout) *kout = k;
    return q;
}

/* Round to float32 as glTF stores it, renormalize, and put on ref's hemisphere. */
static inline Quat stored(Quat q, Quat ref) {
    double fx = (double)(float)q.x, fy = (double)(float)q.y;
    double fz = (double)(float)q.z, fw = (double)(float)q.w;
    double nrm = sqrt(fx * fx + fy * fy + fz * fz + fw * fw);
    Quat r = {fx / nrm, fy / nrm, fz / nrm, fw / nrm};
    if (qdot(r, ref) < 0) {
        r.x = -r.x;
        r.y = -r.y;
        r.z = -r.z;
        r.w = -r.w;
    }
    return r;
}

/* tb rounded to float32 (glTF stores times as float32), strictly after ta. */
static inline double next_time(double ta, double tb) {
    double t = (double)(float)tb;
    if (t <= ta) t = (double)nextafterf((float)ta, INFINITY);
    return t;
}

/* -- key storage ----------------------------------------------------------------------- */
/* Rotation (rad) a key that decoders may place a 4-D chord eps apart can add to the error, per
 * unit of eps (see certify_rotation). */
static const double SPREAD_FACTOR = 2.01;

/* Rotation keys stored as integers decode to a vector the player uses as it is: not exactly
 * unit length. The certificate uses the decoded key normalized (the rotation it stands for)
 * and adds `nonunit_margin` for what slerp between the raw decoded keys does differently. */

/* meshopt's QUATERNION filter, decoded as meshoptimizer's decoders do (float32 arithmetic):
 * codes (d0, d1, d2, d3) -> four int16 components in x y z w order; `prod` gets the float32
 * products that are rounded to those integers (for quat_code_robust). */
static void quat_filter_decode(const double *code, int out[4], float prod[4]) {
    const float range = 1.f / sqrtf(2.f);
    int d3 = (int)code[3];
    int sf = d3 | 3;
    float ss = range / (float)sf;
    float x = (float)(int)code[0] * ss;
    float y = (float)(int)code[1] * ss;
    float z = (float)(int)code[2] * ss;
    float ww = 1.f - (x * x + (y * y + z * z));
    float w = sqrtf(ww > 0.f ? ww : 0.f);
    int qc = d3 & 3;
    float px = x * 32767.f, py = y * 32767.f, pz = z * 32767.f, pw = w * 32767.f;
    prod[(qc + 1) & 3] = px;
    prod[(qc + 2) & 3] = py;
    prod[(qc + 3) & 3] = pz;
    prod[qc] = pw;
    for (int c = 0; c < 4; c++) out[c] = (int)lrintf(prod[c]);
}

/* How many decoded components decoders may round differently: the spec's pseudo-code and
 * meshoptimizer's scalar decoder sum the squares in another order, divide instead of
 * multiplying by a reciprocal and round halves away from zero, where the SIMD decoders
 * round to even. A product closer to a half than float32 can tell apart (x, y, z: a few
 * ulps; w: the spread of 1 - x^2 - y^2 - z^2 over summation orders, through the square
 * root) may decode one unit either way. */
static int quat_code_ambiguous(const float prod[4], int qc) {
    int count = 0;
    for (int c = 0; c < 4; c++) {
        double p = fabs((double)prod[c]);
        double frac = p - floor(p);
        if (fabs(frac - 0.5) < (c == qc ? 0.02 : 0.006)) count++;
    }
    return count;
}

static double snorm_scale(int vcodec) {
    switch (vcodec) {
    case VALUE_SNORM16:
    case VALUE_QUAT:
        return 32767.0;
    case VALUE_SNORM8:
        return 127.0;
    case VALUE_UNORM16:
        return 65535.0;
    case VALUE_UNORM8:
        return 255.0;
    }
    return 1.0;
}

/* The rotation a stored key stands for (unit) and the length of what the player decodes;
 * with `spread`, how far (4-D chord, relative to the length) decoders may place it apart
 * (QUATERNION filter keys with a component on a rounding tie: one unit of 1/32767 each). */
static Quat key_quat_spread(const Config *C, const double *v, double *length, double *spread) {
    double d[4];
    if (spread) *spread = 0.0;
    if (C->vcodec == VALUE_FLOAT32) {
        *length = 1.0;
        return load_q(v);
    }
    if (C->vcodec == VALUE_QUAT) {
        int D[4];
        float prod[4];
        quat_filter_decode(v, D, prod);
        for (int c = 0; c < 4; c++) d[c] = fmax((double)D[c] / 32767.0, -1.0);
        int qc = (int)v[3] & 3;
        int amb = quat_code_ambiguous(prod, qc);
        if (spread && amb) {
            double nrm = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + d[3] * d[3]);
            *spread = sqrt((double)amb) / 32767.0 / nrm;
        }
        /* The reconstructed component is the largest (at least 1/2) in every code the
         * encoder makes; one that is not may decode anywhere near zero: never certified. */
        if (spread && !(prod[qc] >= 16000.f)) *spread = 1.0;
    } else {
        double sc = snorm_scale(C->vcodec);
        for (int c = 0; c < 4; c++) d[c] = fmax(v[c] / sc, -1.0);
    }
    double nrm = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + d[3] * d[3]);
    *length = nrm;
    Quat q = {d[0] / nrm, d[1] / nrm, d[2] / nrm, d[3] / nrm};
    return q;
}

static inline Quat key_quat(const Config *C, const double *v, double *length) {
    return key_quat_spread(C, v, length, NULL);
}

/* The value a stored vector key decodes to. */
static void key_vec(const Config *C, const double *v, Py_ssize_t wd, double *out) {
    switch (C->vcodec) {
    case VALUE_EXP:
        for (Py_ssize_t c = 0; c < wd; c++) out[c] = v[c] * C->vstep[c];
        return;
    case VALUE_SNORM16:
    case VALUE_SNORM8:
        for (Py_ssize_t c = 0; c < wd; c++) out[c] = fmax(v[c] / snorm_scale(C->vcodec), -1.0);
        return;
    case VALUE_UNORM16:
    case VALUE_UNORM8:
        for (Py_ssize_t c = 0; c < wd; c++) out[c] = v[c] / snorm_scale(C->vcodec);
        return;
    }
    memcpy(out, v, (size_t)wd * sizeof(double));
}

static inline double clampd(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* |dot(D / |D|, c)| for a decoded integer key D: the closer to 1, the closer the rotation. */
static inline double code_fit(const double D[4], Quat c, double *nrm) {
    *nrm = sqrt(D[0] * D[0] + D[1] * D[1] + D[2] * D[2] + D[3] * D[3]);
    return fabs(D[0] * c.x + D[1] * c.y + D[2] * c.z + D[3] * c.w) / *nrm;
}

/* The QUATERNION filter codes closest (in angle) to the unit rotation c at K bits, among
 * the 27 around the rounded smallest three. The component left out (and rebuilt by the
 * decoder) is the largest, or the previous key's (`prev`: its codes, or NULL) while that one
 * stays at least 1/2 and the others within the filter's range 1/sqrt(2): a change of it moves
 * every stored component, which the codec's deltas pay for. */
static void encode_quat_filter(Quat c, int K, const double *prev, double *out) {
    double q[4] = {c.x, c.y, c.z, c.w};
    int qc = 0;
    for (int i = 1; i < 4; i++)
        if (fabs(q[i]) > fabs(q[qc])) qc = i;
    if (prev != NULL) {
        int pc = (int)prev[3] & 3;
        int fits = fabs(q[pc]) >= 0.5;
        for (int j = 1; j < 4; j++)
            if (!(fabs(q[(pc + j) & 3]) <= 0.7071)) fits = 0;
        if (fits) qc = pc;
    }
    double sign = q[qc] < 0 ? -1.0 : 1.0;
    int sf = (1 << (K - 1)) - 1;
    double s = sqrt(2.0) * sf * sign;
    int r[3];
    for (int j = 0; j < 3; j++)
        r[j] = (int)clampd(nearbyint(q[(qc + 1 + j) & 3] * s), -sf, sf);
    double best = INFINITY;
    double code[4] = {0, 0, 0, (double)((sf & ~3) | qc)};
    double pick[4] = {r[0], r[1], r[2], code[3]};
    for (int k = 0; k < 27; k++) {
        /* k = 13 is the rounded point itself: try it first (ties keep it). */
        int kk = (k + 13) % 27;
        int dj[3] = {kk % 3 - 1, (kk / 3) % 3 - 1, kk / 9 - 1};
        int ok = 1;
        for (int j = 0; j < 3; j++) {
            int v = r[j] + dj[j];
            if (v < -sf || v > sf) ok = 0;
            code[j] = v;
        }
        if (!ok) continue;
        int D[4];
        float prod[4];
        quat_filter_decode(code, D, prod);
        double Dd[4] = {D[0], D[1], D[2], D[3]}, nrm;
        /* The angle to c, plus what a rounding tie adds to the certificate (key_quat_spread:
         * a key decoders may place eps apart costs up to SPREAD_FACTOR eps). */
        double fit = code_fit(Dd, c, &nrm);
        double score = 2.0 * acos(fit < 1.0 ? fit : 1.0) +
                       SPREAD_FACTOR * sqrt((double)quat_code_ambiguous(prod, qc)) / 32767.0 / nrm;
        if (score < best) {
            best = score;
            memcpy(pick, code, sizeof(pick));
        }
    }
    memcpy(out, pick, sizeof(pick));
}

/* snorm8 codes closest to c among the 16 floor/ceil combinations whose length stays within
 * the Khronos validator's unit-length threshold (0.00769); snorm16 rounds each component. */
static void encode_snorm_quat(Quat c, int vcodec, double *out) {
    double q[4] = {c.x, c.y, c.z, c.w};
    double sc = snorm_scale(vcodec);
    if (vcodec == VALUE_SNORM16) {
        for (int i = 0; i < 4; i++) out[i] = clampd(nearbyint(q[i] * sc), -sc, sc);
        return;
    }
    double best = -1.0, best_any = -1.0;
    double pick[4], pick_any[4];
    for (int m = 0; m < 16; m++) {
        double D[4], nrm;
        for (int i = 0; i < 4; i++)
            D[i] = clampd((m >> i & 1) ? ceil(q[i] * sc) : floor(q[i] * sc), -sc, sc);
        double fit = code_fit(D, c, &nrm);
        if (fit > best_any) {
            best_any = fit;
            memcpy(pick_any, D, sizeof(D));
        }
        if (fabs(nrm / sc - 1.0) < 0.0075 && fit > best) {
            best = fit;
            memcpy(pick, D, sizeof(D));
        }
    }
    memcpy(out, best >= 0 ? pick : pick_any, sizeof(pick));
}

/* The stored key for the rotation c (prev: the previous key, for float32's hemisphere;
 * prev_code: its codes, NULL for none). */
static void encode_rot(const Config *C, Quat c, Quat prev, const double *prev_code,
                       double *out) {
    if (C->vcodec == VALUE_QUAT) {
        encode_quat_filter(c, C->vbits, prev_code, out);
    } else if (C->vcodec == VALUE_SNORM16 || C->vcodec == VALUE_SNORM8) {
        encode_snorm_quat(c, C->vcodec, out);
    } else {
        Quat q = stored(c, prev);
        out[0] = q.x;
        out[1] = q.y;
        out[2] = q.z;
        out[3] = q.w;
    }
}

/* The stored key for the vector value v. */
static void encode_vec(const Config *C, const double *v, Py_ssize_t wd, double *out) {
    for (Py_ssize_t c = 0; c < wd; c++) {
        switch (C->vcodec) {
        case VALUE_EXP:
            out[c] = clampd(nearbyint(v[c] / C->vstep[c]), -8388607.0, 8388607.0);
            break;
        case VALUE_SNORM16:
        case VALUE_SNORM8: {
            double sc = snorm_scale(C->vcodec);
            out[c] = clampd(nearbyint(v[c] * sc), -sc, sc);
            break;
        }
        case VALUE_UNORM16:
        case VALUE_UNORM8: {
            double sc = snorm_scale(C->vcodec);
            out[c] = clampd(nearbyint(v[c] * sc), 0.0, sc);
            break;
        }
        default:
            out[c] = (double)(float)v[c];
        }
    }
}

/* How far (rad) a player's slerp between raw decoded keys of lengths na, nb can turn from
 * slerp between the same keys normalized, for keys `angle` (rad, rotation) apart.
 *
 * Both keys' player output is a positive combination alpha P + beta Q, so it lies on the arc
 * between the normalized keys p, q (4-D angle a = angle / 2), at phi = atan2(r sin a, 1 + r
 * cos a) with r = beta / alpha; d phi / d ln r <= tan(a / 2) / 2, so the rotation (2 phi)
 * moves at most tan(a / 2) |ln r' - ln r|. The player's r' differs from slerp's by the
 * lengths (ln(nb / na)) and by using a' = acos(na nb cos a) for a: ln r = h(a) = ln sin(t a)
 * - ln sin((1 - t) a) has |h'(x)| <= x (x cot x has a slope of at most x on [0, pi/2]), so
 * |h(a') - h(a)| <= |a' - a| max(a, a'). A player that falls back to lerp for close keys
 * (or whose a' is undefined) is off by nlerp's deviation instead of the a' term. Players
 * that lerp (--player nlerp) only see the lengths. */
static double nonunit_margin(double angle, double na, double nb, int nlerp, const double *table) {
    if (na == 1.0 && nb == 1.0) return 0.0;
    double a = 0.5 * angle;
    double lr = fabs(log(nb / na));
    double th = tan(0.5 * a);
    if (nlerp) return th * lr;
    double cosp = na * nb * cos(a);
    double slerp_bound = INFINITY;
    if (cosp < 1.0) {
        double a2 = acos(cosp);
        slerp_bound = th * (lr + fabs(a2 - a) * fmax(a, a2));
    }
    if (a < 0.05 || !isfinite(slerp_bound)) {
        int deg = (int)ceil(angle * (180.0 / M_PI));
        double lerp_bound = th * lr + table[deg > 180 ? 180 : (deg < 0 ? 0 : deg)];
        return isfinite(slerp_bound) ? fmax(slerp_bound, lerp_bound) : lerp_bound;
    }
    return slerp_bound;
}

/* A key time strictly after ta for the requested tb: float32 (next_time), or on the time
 * lattice, or (tsnap) the dyadic k 2^-j with the fewest significant bits in
 * [tb - tsnap (tb - ta), tb] (float32 times with many trailing zero bits compress well:
 * the segment loses at most that share of its length); the source's last time is always
 * allowed (and never passed). */
static inline double key_time(const Source *S, const Config *C, double ta, double tb) {
    if (C->tsnap > 0.0) {
        double end = S->s[S->n - 1];
        double t = next_time(ta, tb);
        if (t >= end) return end;
        double lo = t - C->tsnap * (t - ta);
        for (int j = -8; j < 150; j++) {
            double h = ldexp(1.0, -j);
            double c = h * floor(t / h);
            if (c >= lo && c > ta && (double)(float)c == c) return c;
        }
        return t;
    }
    if (!(C->tstep > 0.0)) return next_time(ta, tb);
    double end = S->s[S->n - 1], h = C->tstep;
    if (tb >= end) return end;
    double t = h * nearbyint(tb / h);
    if (t <= ta) t = h * (floor(ta / h) + 1.0);
    return t >= end ? end : t;
}

/* -- rotation certificate --------------------------------------------------------------- */
/* ref_at(S, t, k), from the work area's memos when they hold it: the source at the current
 * key's time, and at the last proposed key time (the candidate's, in the same segment). */
static inline Quat source_at(const Source *S, const struct Work *W, double t, Py_ssize_t k) {
    if (W && W->memo_ok && W->memo_k == k && memcmp(&W->memo_t, &t, sizeof t) == 0)
        return W->memo_src;
    return ref_at(S, t, k);
}

/* angle_between(source_at(S, W, t, k), q): every trial from one key measures it. */
static inline double start_error(const Source *S, struct Work *W, double t, Py_ssize_t k,
                                 Quat q) {
    int memo = W && W->memo_ok && W->memo_k == k && memcmp(&W->memo_t, &t, sizeof t) == 0;
    if (memo && W->start_ok && memcmp(&W->start_q, &q, sizeof q) == 0) return W->start_e;
    double e = angle_between(memo ? W->memo_src : ref_at(S, t, k), q);
    if (memo) {
        W->start_ok = 1;
        W->start_q = q;
        W->start_e = e;
    }
    return e;
}

static inline Quat source_end(const Source *S, const struct Work *W, double t, Py_ssize_t k) {
    if (W && W->end_ok && W->end_k == k && memcmp(&W->end_t, &t, sizeof t) == 0)
        return W->end_src;
    return ref_at(S, t, k);
}

/* |w[k] - Omega|: how fast the error angle between source segment k (spatial angular
 * velocity w[k]; a single-key source stands still) and an output segment turning at Omega can
 * change (rad/s), the Lipschitz constant of the certificate (see _certify.py). */
static inline double rate_gap(const Source *S, Py_ssize_t k, double ox, double oy, double oz) {
    double dx, dy, dz;
    if (S->n > 1) {
        const double *w = S->w + 3 * k;
        dx = w[0] - ox;
        dy = w[1] - oy;
        dz = w[2] - oz;
    } else {
        dx = -ox;
        dy = -oy;
        dz = -oz;
    }
    return sqrt(dx * dx + dy * dy + dz * dz);
}

/* The largest error on a piece of length L with end errors e0, e1 and Lipschitz constant d:
 * (e0 + e1 + d L) / 2, and never below the larger end. */
static inline double lipschitz_bound(double e0, double e1, double d, double L) {
    double hi = e0 > e1 ? e0 : e1;
    double bound = 0.5 * (e0 + e1 + d * L);
    return bound < hi ? hi : bound;
}

/* fmax(1.0, x), inline (libm's fmax is a call): the same for every x, NaN included. */
static inline double at_least_1(double x) { return x > 1.0 ? x : 1.0; }

/* Room for one more pending piece; 0 when out of memory (the piece is then refined now). */
static int grow_pending(Trial *tr) {
    Py_ssize_t cap = tr->cap ? 2 * tr->cap : 64;
    Pending *p = realloc(tr->p, (size_t)cap * sizeof(Pending));
    if (!p) return 0;
    tr->p = p;
    tr->cap = cap;
    return 1;
}

#define STACK_DEPTH 50

/* 0.375 |w[k] x Omega| (1 + 1e-9): on a piece of source segment k and an output segment
 * turning at Omega, the error exceeds the mean of its end values by at most this times the
 * piece's length squared, or else stays below the larger end (see piece_convex), while
 * both stay below 3 rad. */
static inline double convex_bulge(const Source *S, Py_ssize_t k, double ox, double oy,
                                  double oz) {
    if (S->n < 2) return 0.0;
    const double *w = S->w + 3 * k;
    double cx = w[1] * oz - w[2] * oy, cy = w[2] * ox - w[0] * oz, cz = w[0] * oy - w[1] * ox;
    return 0.375 * sqrt(cx * cx + cy * cy + cz * cz) * (1.0 + 1e-9);
}

/* The convex bound on a piece of length L with end errors e0, e1 and Lipschitz constant d:
 * max(e0, e1, (e0 + e1) / 2 + bulge L^2) (plus a margin for rounding; see piece_convex),
 * +inf where it does not hold (an error that may reach 3 rad on the piece). Where the
 * error changes along the piece by 2 bulge L^2 or more it is the larger end itself. */
static inline double convex_peak(double e0, double e1, double d, double L, double bulge) {
    if (!(e0 + d * L < 3.0) || !(e1 < 3.0)) return INFINITY;
    const double hi = e0 > e1 ? e0 : e1, mid = 0.5 * (e0 + e1) + bulge * L * L;
    return (hi > mid ? hi : mid) + 1e-12;
}

/* Evaluations one piece may spend on branch and bound; past it the remaining bounds are
 * accepted as they are (still upper bounds, only less tight). */
#define PIECE_BUDGET 4096

/* Certified max error on one piece [t0, t1] (one source segment k, one output segment) by
 * branch and bound. A sub-piece's bound, the smaller of its Lipschitz bound (e0 + e1 + d h)/2
 * and its convex bound (convex_peak: its larger end, or its ends' mean plus bulge h^2), is
 * accepted when it is within `limit` and at most `slack` above *lower, the largest error
 * evaluated so far on the output segment (so the result is within slack of the true
 * maximum); otherwise the sub-piece is split at its midpoint, where the error is evaluated
 * exactly. Returns the bound, or a value above `limit` as soon as one is proven or the
 * bound cannot be brought under it. */
static double piece_bound(const Source *S, Py_ssize_t k, double ta, Quat qa, double ox,
                          double oy, double oz, double t0, double e0, double t1, double e1,
                          double d, double limit, double slack, double *lower, double *where) {
    double stack[STACK_DEPTH][4];
    int top = 0, budget = PIECE_BUDGET;
    stack[0][0] = t0;
    stack[0][1] = e0;
    stack[0][2] = t1;
    stack[0][3] = e1;
    double worst = e0 > e1 ? e0 : e1;
    *where = e0 >= e1 ? t0 : t1;
    const int depth_cap = STACK_DEPTH - 2;
    const double bulge = convex_bulge(S, k, ox, oy, oz);
    while (top >= 0) {
        double a = stack[top][0], ea = stack[top][1], b = stack[top][2], eb = stack[top][3];
        top--;
        double hi = ea > eb ? ea : eb;
        double bound = lipschitz_bound(ea, eb, d, b - a);
        /* (The convex bound, tighter on short sub-pieces: quadratic in their length.) */
        double peak = convex_peak(ea, eb, d, b - a, bulge);
        if (peak < bound) bound = peak;
        int stop = b - a <= 1e-12 * at_least_1(fabs(b)) || top >= depth_cap - 1 || budget <= 0;
        if (bound <= limit && (bound - *lower <= slack || stop)) {
            if (bound > worst) {
                worst = bound;
                *where = 0.5 * (a + b);
            }
            continue;
        }
        if (hi > limit || stop) {
            *where = 0.5 * (a + b);
            return bound > hi ? bound : hi;
        }
        double m = 0.5 * (a + b);
        Quat r = ref_at(S, m, k);
        Quat q = exp_apply(ox, oy, oz, m - ta, qa);
        double em = angle_between(r, q);
        budget--;
        if (em > *lower) *lower = em;
        top++;
        stack[top][0] = a;
        stack[top][1] = ea;
        stack[top][2] = m;
        stack[top][3] = em;
        top++;
        stack[top][0] = m;
        stack[top][1] = em;
        stack[top][2] = b;
        stack[top][3] = eb;
    }
    return worst;
}

/* Certified max error (rad) of the output segment (ta, qa)-(tb, qb) against the source, and
 * where the bound peaks. Stops early (returning a value > limit) once the error is proven
 * above `limit`; a step longer than `max_step` returns +inf. `slack` (rad): how far above
 * the largest evaluated error the returned bound may stay (+inf: plain Lipschitz bounds,
 * refined only where they exceed `limit`). qa, qb are unit; na, nb the lengths of the keys
 * a player decodes (1 for float32 keys: see nonunit_margin) and `spread` the sum of how far
 * decoders may place the two keys apart (4-D chords, ~3e-5): moving one end of a geodesic
 * of at most 90 degrees by eps moves each of its points by at most eps to first order (the
 * radial part scales by the fraction, the transverse part by sin(u a) / sin(a) <= 1), so the
 * rotation by 2 spread; SPREAD_FACTOR = 2.01 covers the second order. */
static double certify_rotation(const Source *S, double ta, Quat qa, double tb, Quat qb,
                               double na, double nb, double spread, Py_ssize_t ka,
                               double limit, int nlerp, double max_step, double slack,
                               const double *table, const struct Work *W, double *where) {
    double ox, oy, oz;
    double seg_angle = rate(qa, qb, tb - ta, &ox, &oy, &oz);
    *where = ta;
    if (!(seg_angle <= max_step)) return INFINITY; /* also a NaN angle: nothing certifies */
    double extra = 0.0;
    if (nlerp) {
        int deg = (int)ceil(seg_angle * (180.0 / M_PI));
        extra = table[deg > 180 ? 180 : deg];
    }
    extra += nonunit_margin(seg_angle, na, nb, nlerp, table) + SPREAD_FACTOR * spread;
    double inner = limit - extra;
    const Py_ssize_t n = S->n;
    Py_ssize_t k = seg_of(S, ta, ka);
    double e_prev = angle_between(source_at(S, W, ta, k), qa);
    if (isnan(e_prev)) return INFINITY; /* a NaN never certifies */
    double worst = e_prev, lower = e_prev;
    double tau_prev = ta;
    while (tau_prev < tb) {
        /* The next breakpoint: the end of source segment k, or tb. */
        double tau;
        Quat r;
        if (k + 1 < n && S->s[k + 1] < tb && S->s[k + 1] > tau_prev) {
            tau = S->s[k + 1];
            r = src_q(S, k + 1);
        } else {
            /* tb itself (also past the source's last key, where it holds its end value) */
            tau = tb;
            r = source_end(S, W, tb, k);
        }
        double e = angle_between(r, exp_apply(ox, oy, oz, tau - ta, qa));
        if (e > lower) lower = e;
        const double d = rate_gap(S, k, ox, oy, oz);
        double bound = lipschitz_bound(e_prev, e, d, tau - tau_prev);
        double at;
        if (bound <= inner && bound - lower <= slack) {
            at = 0.5 * (tau_prev + tau); /* the Lipschitz bound suffices (the usual case) */
        } else {
            /* piece_bound's first step, inline (it most often ends there): the convex bound */
            const double peak = convex_peak(e_prev, e, d, tau - tau_prev,
                                            convex_bulge(S, k, ox, oy, oz));
            const double hi = e_prev > e ? e_prev : e;
            if (peak < bound && peak <= inner && peak - lower <= slack) {
                bound = peak;
                at = peak > hi ? 0.5 * (tau_prev + tau) : (e_prev >= e ? tau_prev : tau);
            } else {
                bound = piece_bound(S, k, ta, qa, ox, oy, oz, tau_prev, e_prev, tau, e, d, inner,
                                    slack, &lower, &at);
            }
        }
        if (isnan(bound)) {
            *where = at;
            return INFINITY;
        }
        if (bound > worst) {
            worst = bound;
            *where = at;
            if (worst > inner) return worst + extra;
        }
        e_prev = e;
        tau_prev = tau;
        if (tau < tb && k < n - 2) k++;
    }
    return worst + extra;
}

/* Whether branch and bound (piece_bound with slack +inf) surely brings the piece [t0, t1]
 * of source segment k under `limit`, without running it: then a certification that only
 * needs to know whether it passes can skip it.
 *
 * On the piece both curves are geodesics: the source q_ref(t0 + u) = exp(u w / 2) A and the
 * output exp(u W / 2) B (spatial rates w, W). The error rotation is G(u) = A* Z(u) B with
 * Z(u) = exp(-u w / 2) exp(u W / 2). Against the geodesic G_Y(u) = A* Y(u) B, Y(u) =
 * exp(u (W - w) / 2), the angle differs by at most the angle of D = Y* Z (the angle is a
 * bi-invariant metric), and D' = (1/2) Y* (Z W Z* - W) Z turns at |R_Z W - W| = |R(-u w) W -
 * W| <= u |w x W| = u c, so angle(D(u)) <= c u^2 / 2. The angle from the identity along a
 * geodesic (acos of |a sinusoid|) is convex while it stays below pi (e0 + d L < pi), so
 * with s = u / L the error is at most (1 - s) e0 + s (e1 + c L^2 / 2) + c L^2 s^2 / 2; the
 * same from the other end (time reversed) with 1 - s for s; the smaller of the two is
 * (1 - s) e0 + s e1 + (c L^2 / 2) min(s + s^2, (1 - s) + (1 - s)^2). On each half of the
 * piece this is convex in s (the min is s + s^2 on s <= 1/2, its mirror beyond), so its
 * largest value is at s = 0, 1/2 or 1: max(e0, e1, (e0 + e1) / 2 + 0.375 c L^2)
 * (convex_peak), a bound on the error's true maximum on the piece.
 * Branch and bound accepts every sub-piece of width h once its bound (ea + eb + d h) / 2
 * <= limit, which holds for h <= L / 4096 when max + d L / 8192 is under the limit (with a
 * margin for rounding, far above the evaluations' own): at most 4095 evaluations, 12 levels
 * deep, never narrower than its 1e-12 floor (checked), so none of its stops is reached and
 * it accepts the piece. */
static inline int piece_convex(const Source *S, Py_ssize_t k, double ox, double oy, double oz,
                               double t0, double e0, double t1, double e1, double d,
                               double limit) {
    double L = t1 - t0;
    if (!(L > 4.2e-9 * at_least_1(fabs(t1)))) return 0;
    double peak = convex_peak(e0, e1, d, L, convex_bulge(S, k, ox, oy, oz));
    return peak + d * L * (1.0 / 8000) <= limit;
}

/* certify_rotation with slack +inf for a caller that only needs to know whether the segment
 * certifies within `limit` (and, when it does not, the value): the same pass or fail, and
 * the same value for a failure (pieces are taken in order, each accepted or refused as
 * certify_rotation does), but a piece that piece_convex shows branch and bound would accept
 * is left pending instead of refined. A pass with pieces pending returns a value <= limit
 * and keeps them in *tr: finish_trial gives certify_rotation's value and where. Used only
 * when limit - extra + extra <= limit (any value under `inner` then passes, as there). */
static double certify_decide(const Source *S, double ta, Quat qa, double tb, Quat qb, double na,
                             double nb, double spread, Py_ssize_t ka, double limit, int nlerp,
                             double max_step, const double *table, struct Work *W,
                             Trial *tr, double *where) {
    double ox, oy, oz;
    double seg_angle = rate(qa, qb, tb - ta, &ox, &oy, &oz);
    *where = ta;
    tr->count = 0;
    if (!(seg_angle <= max_step)) return INFINITY;
    double extra = 0.0;
    if (nlerp) {
        int deg = (int)ceil(seg_angle * (180.0 / M_PI));
        extra = table[deg > 180 ? 180 : deg];
    }
    extra += nonunit_margin(seg_angle, na, nb, nlerp, table) + SPREAD_FACTOR * spread;
    double inner = limit - extra;
    const int convex = inner + extra <= limit;
    const Py_ssize_t n = S->n;
    Py_ssize_t k = seg_of(S, ta, ka);
    double e_prev = start_error(S, W, ta, k, qa);
    if (isnan(e_prev)) return INFINITY;
    double worst = e_prev, lower = e_prev;
    Py_ssize_t index = 0, worst_index = 0;
    double tau_prev = ta;
    /* Breakpoints are taken BLOCK at a time: their errors are independent, so they are
     * measured together (the processor overlaps them), then the pieces in order. */
    enum { BLOCK = 4 };
    double taus[BLOCK], errs[BLOCK];
    Py_ssize_t ks[BLOCK];
    int have = 0, next = 0;
    Py_ssize_t kx = k;
    double tx = ta;
    while (tau_prev < tb) {
        if (next == have) {
            have = next = 0;
            while (have < BLOCK && tx < tb) {
                double tau;
                Quat r;
                if (kx + 1 < n && S->s[kx + 1] < tb && S->s[kx + 1] > tx) {
                    tau = S->s[kx + 1];
                    r = src_q(S, kx + 1);
                } else {
                    tau = tb;
                    r = source_end(S, W, tb, kx);
                }
                taus[have] = tau;
                ks[have] = kx;
                errs[have] = angle_between(r, exp_apply(ox, oy, oz, tau - ta, qa));
                have++;
                tx = tau;
                if (tau < tb && kx < n - 2) kx++;
            }
        }
        double tau = taus[next], e = errs[next];
        k = ks[next];
        next++;
        index++;
        if (e > lower) lower = e;
        const double d = rate_gap(S, k, ox, oy, oz);
        const double hi = e_prev > e ? e_prev : e;
        double bound = lipschitz_bound(e_prev, e, d, tau - tau_prev);
        double at;
        if (bound <= inner) {
            at = 0.5 * (tau_prev + tau);
        } else if (convex && hi <= inner &&
                   piece_convex(S, k, ox, oy, oz, tau_prev, e_prev, tau, e, d, inner) &&
                   (tr->count < tr->cap || grow_pending(tr))) {
            Pending *pc = &tr->p[tr->count++];
            pc->k = k;
            pc->index = index;
            pc->t0 = tau_prev;
            pc->e0 = e_prev;
            pc->t1 = tau;
            pc->e1 = e;
            pc->d = d;
            e_prev = e;
            tau_prev = tau;
            continue;
        } else {
            bound = piece_bound(S, k, ta, qa, ox, oy, oz, tau_prev, e_prev, tau, e, d, inner,
                                INFINITY, &lower, &at);
        }
        if (isnan(bound)) {
            *where = at;
            return INFINITY;
        }
        if (bound > worst) {
            worst = bound;
            *where = at;
            worst_index = index;
            if (worst > inner) return worst + extra;
        }
        e_prev = e;
        tau_prev = tau;
    }
    if (tr->count > 0) {
        tr->ta = ta;
        tr->qa = qa;
        tr->ox = ox;
        tr->oy = oy;
        tr->oz = oz;
        tr->inner = inner;
        tr->extra = extra;
        tr->worst = worst;
        tr->where = *where;
        tr->worst_index = worst_index;
    }
    return worst + extra;
}

/* certify_rotation's value (and where) of a trial that certify_decide passed with pieces
 * pending: their branch-and-bound values, and the first piece (in time) with the largest. */
static double finish_trial(const Source *S, const Trial *tr, double *where) {
    double worst = tr->worst, at_worst = tr->where;
    Py_ssize_t index = tr->worst_index;
    for (Py_ssize_t i = 0; i < tr->count; i++) {
        const Pending *pc = &tr->p[i];
        double lower = 0.0, at;
        double v = piece_bound(S, pc->k, tr->ta, tr->qa, tr->ox, tr->oy, tr->oz, pc->t0, pc->e0,
                               pc->t1, pc->e1, pc->d, tr->inner, INFINITY, &lower, &at);
        if (v > worst || (v == worst && pc->index < index)) {
            worst = v;
            at_worst = at;
            index = pc->index;
        }
    }
    *where = at_worst;
    return worst + tr->extra;
}

/* An upper bound on certify_rotation's value for the same segment (limit and max_step
 * +inf), without branch and bound: every piece's Lipschitz bound (branch and bound only
 * lowers it: a sub-piece's bound is within the piece's, the errors being Lipschitz with the
 * same constant), plus a margin for rounding. NaN (never below anything) where
 * certify_rotation could give +inf. */
static double certify_rotation_upper(const Source *S, double ta, Quat qa, double tb, Quat qb,
                                     double na, double nb, double spread, Py_ssize_t ka,
                                     int nlerp, const double *table) {
    double ox, oy, oz;
    double seg_angle = rate(qa, qb, tb - ta, &ox, &oy, &oz);
    if (!isfinite(seg_angle)) return NAN;
    double extra = 0.0;
    if (nlerp) {
        int deg = (int)ceil(seg_angle * (180.0 / M_PI));
        extra = table[deg > 180 ? 180 : deg];
    }
    extra += nonunit_margin(seg_angle, na, nb, nlerp, table) + SPREAD_FACTOR * spread;
    const Py_ssize_t n = S->n;
    Py_ssize_t k = seg_of(S, ta, ka);
    double e_prev = angle_between(ref_at(S, ta, k), qa);
    double worst = e_prev;
    double tau_prev = ta;
    while (tau_prev < tb) {
        double tau;
        Quat r;
        if (k + 1 < n && S->s[k + 1] < tb && S->s[k + 1] > tau_prev) {
            tau = S->s[k + 1];
            r = src_q(S, k + 1);
        } else {
            /* tb itself (also past the source's last key, where it holds its end value) */
            tau = tb;
            r = ref_at(S, tb, k);
        }
        double e = angle_between(r, exp_apply(ox, oy, oz, tau - ta, qa));
        const double d = rate_gap(S, k, ox, oy, oz);
        double bound = lipschitz_bound(e_prev, e, d, tau - tau_prev);
        if (!(bound <= INFINITY)) return NAN; /* NaN */
        if (bound > worst) worst = bound;
        e_prev = e;
        tau_prev = tau;
        if (tau < tb && k < n - 2) k++;
    }
    return (worst + extra) * (1.0 + 1e-12) + 1e-13;
}

/* Largest angle between the piecewise-slerp source and the constant q: on each source
 * segment the error is Lipschitz with the segment's angular speed. Stops at the first bound
 * above `limit` (+inf: never), returning it. */
static double certify_constant(const Source *S, Quat q, double limit, double *where) {
    double worst = 0.0;
    *where = S->s[0];
    double e_prev = angle_between(src_q(S, 0), q);
    if (isnan(e_prev)) return INFINITY;
    for (Py_ssize_t k = 0; k + 1 < S->n; k++) {
        Quat a = src_q(S, k), b = src_q(S, k + 1);
        double e = angle_between(b, q);
        double bound = 0.5 * (e_prev + e + angle_between(a, b));
        if (bound < e) bound = e;
        if (isnan(bound)) return INFINITY;
        if (bound > worst) {
            worst = bound;
            *where = 0.5 * (S->s[k] + S->s[k + 1]);
            if (worst > limit) return worst; /* (the caller only needs to know) */
        }
        e_prev = e;
    }
    return worst;
}

/* The stored key value proposed at tb for a segment starting at (ta, qa).
 *
 * On the curve (fit false), or shifted towards the side the source bulges to between ta and
 * tb by `shift` times the on-curve chord's largest miss: consecutive chords then use the
 * error band on both sides of the curve (for steady curvature the chord error halves, so
 * segments can be about sqrt(2) longer). The certificate still checks the stored keys.
 *
 * A value further than max_step from qa along the source's motion (which includes a source
 * that turns 180 degrees or more, where the shortest arc would go the wrong way) is pulled
 * back towards qa on the great circle through both, in the source's sign-continuous frame, to
 * just under max_step: an exact 180-degree step then becomes one unambiguous 179.98-degree
 * step whose end is 0.02 degrees off the source, if the tolerance allows it. */
static Quat candidate(const Source *S, const Config *C, double ta, double tb, int fit,
                      double shift, Py_ssize_t hint, Quat qa, double max_step) {
    /* (Returns the unit value before storage: the caller stores it with its codec.) */
    struct Work *W = C->work;
    Py_ssize_t kb = seg_of(S, tb, hint);
    Quat c = ref_at(S, tb, kb);
    if (W) {
        W->end_ok = 1;
        W->end_t = tb;
        W->end_k = kb;
        W->end_src = c;
    }
    Py_ssize_t ka;
    Quat a = src_at(S, C, ta, hint, &ka);
    /* No fit across a turn too long for one step (the chord's arc would be ambiguous). */
    if (fit && qdot(a, c) > (W ? W->cos_half_step : cos(0.5 * max_step))) {
        double ox, oy, oz;
        rate(a, c, tb - ta, &ox, &oy, &oz);
        /* Where the on-curve chord misses the source most: a source key (corner) inside, or
         * the midpoint when there is none. */
        double bx = 0.0, by = 0.0, bz = 0.0;
        const Py_ssize_t n = S->n;
        /* The misses at the source keys inside (at most 8: long spans of dense keys use the
         * midpoint, which shows the bulge), each rate(chord, key, 1.0) in parts. */
        Quat miss[8];
        double vn[8];
        int count = 0;
        if (kb - ka <= 8) {
            for (Py_ssize_t k = ka; k + 1 < n - 1 && S->s[k + 1] < tb && count < 8; k++) {
                Quat chord = exp_apply(ox, oy, oz, S->s[k + 1] - ta, a);
                miss[count] = rate_parts(chord, src_q(S, k + 1), &vn[count]);
                count++;
            }
        }
        if (count == 0) {
            double tm = 0.5 * (ta + tb);
            Quat chord = exp_apply(ox, oy, oz, tm - ta, a);
            rate(chord, ref_at(S, tm, seg_of(S, tm, ka)), 1.0, &bx, &by, &bz);
        } else {
            /* The first key (in time) with the largest angle 2 atan2(vn, w). The angle
             * increases with vn / w, so the likeliest winner is measured first, and a miss
             * whose ratio is surely below the winner's (by far more than atan2's rounding,
             * for ratios up to 1, where atan's relative slope is at least 0.6) needs no
             * atan2; ties go to the earlier key, as a scan in time order gives. */
            int first = 0;
            for (int i = 1; i < count; i++)
                if (vn[i] * miss[first].w > vn[first] * miss[i].w) first = i;
            double best = rate_of(miss[first], vn[first], 1.0, &bx, &by, &bz);
            int best_i = first;
            for (int i = 0; i < count; i++) {
                if (i == first) continue;
                const double bv = vn[best_i], bw = miss[best_i].w, v = vn[i], w = miss[i].w;
                if (v <= w && bv <= bw && bv * w > 1e-280 && v * bw < (1.0 - 1e-9) * (bv * w))
                    continue;
                double vx, vy, vz;
                double ang = rate_of(miss[i], v, 1.0, &vx, &vy, &vz);
                if (ang > best || (ang == best && i < best_i)) {
                    best = ang;
                    best_i = i;
                    bx = vx;
                    by = vy;
                    bz = vz;
                }
            }
        }
        c = exp_apply(bx, by, bz, shift, c);
    }
    if (isfinite(max_step)) {
        /* 4-D angle from qa (in the source's sign-continuous frame: no shortest-arc flip). */
        double d = qdot(qa, c);
        double half_limit = 0.5 * max_step - STEP_MARGIN;
        if (d < (W ? W->cos_half_limit : cos(half_limit))) {
            double theta = acos(d > 1.0 ? 1.0 : (d < -1.0 ? -1.0 : d));
            double st = sin(theta);
            if (st > 1e-9) {
                double wa = sin(theta - half_limit) / st, wc = sin(half_limit) / st;
                Quat r = {wa * qa.x + wc * c.x, wa * qa.y + wc * c.y, wa * qa.z + wc * c.z,
                          wa * qa.w + wc * c.w};
                c = r;
            }
        }
    }
    return c;
}

/* -- vector channels --------------------------------------------------------------------- */
static inline void vec_ref(const Source *S, double t, Py_ssize_t k, double *out) {
    const Py_ssize_t wd = S->width;
    if (S->n == 1) {
        memcpy(out, S->p, (size_t)wd * sizeof(double));
        return;
    }
    double u = (t - S->s[k]) / (S->s[k + 1] - S->s[k]);
    if (u < 0.0) u = 0.0;
    else if (u > 1.0) u = 1.0;
    const double *a = S->p + wd * k, *b = a + wd;
    for (Py_ssize_t c = 0; c < wd; c++) out[c] = a[c] + u * (b[c] - a[c]);
}

/* 0: Euclidean distance; 1: max relative per component; 2: max absolute per component. */
static inline double vec_err(const double *a, const double *b, Py_ssize_t wd, int mode) {
    if (mode == 0) {
        double acc = 0.0;
        for (Py_ssize_t c = 0; c < wd; c++) acc += (a[c] - b[c]) * (a[c] - b[c]);
        return sqrt(acc);
    }
    double worst = 0.0;
    for (Py_ssize_t c = 0; c < wd; c++) {
        double d = fabs(a[c] - b[c]);
        if (mode == 1) d /= fmax(fabs(a[c]), 1e-6);
        if (d > worst) worst = d;
    }
    return worst;
}

/* Exact max error of the linear output segment against the piecewise-linear source: both
 * are linear between breakpoints, so the error peaks at a breakpoint. */
static double certify_vector(const Source *S, double ta, const double *va, double tb,
                             const double *vb, Py_ssize_t ka, int mode, double limit,
                             double *scratch, double *where) {
    const Py_ssize_t n = S->n, wd = S->width;
    double *ref = scratch, *out = scratch + wd;
    Py_ssize_t k = seg_of(S, ta, ka);
    double worst = 0.0;
    double tau = ta;
    *where = ta;
    for (;;) {
        vec_ref(S, tau, k, ref);
        double u = (tau - ta) / (tb - ta);
        for (Py_ssize_t c = 0; c < wd; c++) out[c] = va[c] + u * (vb[c] - va[c]);
        double e = vec_err(ref, out, wd, mode);
        if (isnan(e)) return INFINITY;
        if (e > worst) {
            worst = e;
            *where = tau;
            if (worst > limit) return worst;
        }
        if (tau >= tb) break;
        double nxt = k + 1 < n ? S->s[k + 1] : tb;
        tau = nxt >= tb ? tb : nxt;
        if (tau < tb && k < n - 2) k++;
    }
    return worst;
}

/* -- greedy placement (rotations and vectors) -------------------------------------------- */
/* The previous key qa as a unit rotation on the source's side at ta (NULL: the source there). */
static Quat prev_quat(const Source *S, const Config *C, double ta, Py_ssize_t hint,
                      const double *qa) {
    if (qa == NULL) return src_at(S, C, ta, hint, NULL);
    double length;
    Quat q = key_quat(C, qa, &length);
    if (C->vcodec != VALUE_FLOAT32 && qdot(q, src_at(S, C, ta, hint, NULL)) < 0) {
        q.x = -q.x;
        q.y = -q.y;
        q.z = -q.z;
        q.w = -q.w;
    }
    return q;
}

/* The stored key proposed for an output key at tb (segment starting at ta with the stored key
 * qa; NULL for the first key). */
static void propose(const Source *S, const Config *C, double ta, double tb, int fit,
                    Py_ssize_t hint, const double *qa, double *out) {
    if (C->kind == ROTATION) {
        Quat prev = prev_quat(S, C, ta, hint, qa);
        Quat q = candidate(S, C, ta, tb, fit, C->fit_shift, hint, prev, C->max_step);
        encode_rot(C, q, prev, qa, out);
        if (C->work) {
            C->work->pre = q; /* take_rounding measures it when it is asked for */
        } else if (C->rounding) {
            double length;
            *C->rounding = angle_between(key_quat(C, out, &length), q);
        }
    } else {
        double *v = C->scratch + 2 * S->width, *d = C->scratch + 3 * S->width;
        vec_ref(S, tb, seg_of(S, tb, hint), v);
        encode_vec(C, v, S->width, out);
        if (C->rounding) {
            key_vec(C, out, S->width, d);
            *C->rounding = vec_err(v, d, S->width, C->mode);
        }
    }
}

/* How far storage moved the value the last propose made (stored into `out`). */
static double take_rounding(const Source *S, const Config *C, const double *out) {
    if (!C->rounding) return 0.0;
    if (C->work && C->kind == ROTATION) {
        double length;
        *C->rounding = angle_between(key_quat(C, out, &length), C->work->pre);
    }
    return *C->rounding;
}

/* Certified error of one output segment between stored keys qa, qb. With `tr` (rotations,
 * greedy work area), only whether it passes is sure: see certify_decide (a pass may leave
 * pieces pending in *tr, counted by tr->count). */
static double check_trial(const Source *S, const Config *C, double ta, const double *qa,
                          double tb, const double *qb, Py_ssize_t ka, double limit,
                          double max_step, Trial *tr, double *where) {
    if (C->kind == ROTATION) {
        double na = 1.0, nb = 1.0, sa = 0.0, sb = 0.0;
        Quat a, b;
        if (C->vcodec == VALUE_FLOAT32) { /* (key_quat_spread's first case, inline) */
            a = load_q(qa);
            b = load_q(qb);
        } else {
            a = key_quat_spread(C, qa, &na, &sa);
            b = key_quat_spread(C, qb, &nb, &sb);
        }
        if (C->work) src_at(S, C, ta, ka, NULL); /* (for source_at) */
        if (tr)
            return certify_decide(S, ta, a, tb, b, na, nb, sa + sb, ka, limit, C->nlerp,
                                  max_step, C->nlerp_table, C->work, tr, where);
        return certify_rotation(S, ta, a, tb, b, na, nb, sa + sb, ka, limit, C->nlerp,
                                max_step, INFINITY, C->nlerp_table, C->work, where);
    }
    if (C->vcodec == VALUE_FLOAT32)
        return certify_vector(S, ta, qa, tb, qb, ka, C->mode, limit, C->scratch, where);
    double *va = C->scratch + 2 * S->width, *vb = C->scratch + 3 * S->width;
    key_vec(C, qa, S->width, va);
    key_vec(C, qb, S->width, vb);
    return certify_vector(S, ta, va, tb, vb, ka, C->mode, limit, C->scratch, where);
}

static double check(const Source *S, const Config *C, double ta, const double *qa, double tb,
                    const double *qb, Py_ssize_t ka, double limit, double max_step,
                    double *where) {
    return check_trial(S, C, ta, qa, tb, qb, ka, limit, max_step, NULL, where);
}

/* Error of keeping the single stored value q over the whole source. */
/* (A value above `limit` may stop early: the greedy only needs to know.) */
static double constant_error(const Source *S, const Config *C, const double *q, double limit,
                             double *where) {
    if (C->kind == ROTATION) {
        double length;
        double spread;
        Quat k = key_quat_spread(C, q, &length, &spread);
        return certify_constant(S, k, limit, where) + 2.0 * spread;
    }
    double *v = C->scratch + 2 * S->width;
    key_vec(C, q, S->width, v);
    double worst = 0.0;
    *where = S->s[0];
    for (Py_ssize_t k = 0; k < S->n; k++) {
        double e = vec_err(S->p + S->width * k, v, S->width, C->mode);
        if (isnan(e)) return INFINITY;
        if (e > worst) {
            worst = e;
            *where = S->s[k];
        }
    }
    return worst;
}

/* -- linearized trials ------------------------------------------------------------------ */
/* Dense sources (capture at hundreds of keys per second) give output segments that turn by
 * a few degrees at most, and the search for each segment's end tries ten or so of them.
 * There every rotation a trial involves is within a reach theta of the source at the
 * segment's start a and is written as its rotation vector relative to a: q = E(x) a, with
 * E(x) = exp(x / 2) the rotation by |x| about x. Products become sums by the
 * Baker-Campbell-Hausdorff series to third order,
 *     E(A) E(B) = E(A + B + A x B / 2 + (A x (A x B) + B x (B x A)) / 12 + O(|x|^4)),
 * whose remainder is about 0.0065 theta^4 (measured on random rotations: 7e-7 rad at 0.1
 * rad); theta = min(0.1, (0.05 tol)^(1/4)) keeps it within 4e-4 of the tolerance (0.097 rad
 * at 0.1 degree). A trial then measures the errors the certificate measures, with no
 * quaternion products and no trigonometry. Its verdict only steers the search: the key the
 * search ends on takes the value the series gives (E(x) a, stored as float32) and is
 * certified exactly; where it does not certify, the key is searched for again with exact
 * trials. */
static const double THETA_LINEAR = 0.1;

/* The reach theta (rad) of linearized trials within tolerance tol (see above). */
static inline double linear_reach(double tol) {
    double theta = pow(0.05 * tol, 0.25);
    return theta < THETA_LINEAR ? theta : THETA_LINEAR;
}

static inline Vec3 vec3(double x, double y, double z) {
    Vec3 v = {x, y, z};
    return v;
}
static inline Vec3 vscale(Vec3 a, double f) { return vec3(a.x * f, a.y * f, a.z * f); }
static inline Vec3 vcross(Vec3 a, Vec3 b) {
    return vec3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static inline double vnorm2(Vec3 a) { return a.x * a.x + a.y * a.y + a.z * a.z; }

/* The rotation vector of E(A) E(B), to third order (see above). */
static inline ALWAYS_INLINE Vec3 bch(Vec3 A, Vec3 B) {
    Vec3 AB = vcross(A, B);
    Vec3 D = vcross(vec3(A.x - B.x, A.y - B.y, A.z - B.z), AB); /* A x AB + B x (B x A) */
    return vec3(A.x + B.x + 0.5 * AB.x + D.x * (1.0 / 12),
                A.y + B.y + 0.5 * AB.y + D.y * (1.0 / 12),
                A.z + B.z + 0.5 * AB.z + D.z * (1.0 / 12));
}

/* |bch(u V, Z)|^2 from |V|^2 = v2, V . Z = vz and |Z|^2 = z2, with no vector products:
 * with S = A + B, C = A x B and D = (A - B) x C, S and A - B are orthogonal to C, so
 * S . C = C . D = 0, S . D = -2 |C|^2 and |D|^2 = |A - B|^2 |C|^2; hence |bch(A, B)|^2 =
 * |S|^2 - |C|^2 / 12 + |A - B|^2 |C|^2 / 144, |C|^2 = |A|^2 |B|^2 - (A . B)^2 (the same
 * series, only rounded differently). */
static inline double bch_norm2(double u, double v2, double vz, double z2) {
    const double a2 = u * u * v2, ab = u * vz;
    double c2 = a2 * z2 - ab * ab;
    if (c2 < 0.0) c2 = 0.0;
    const double n2 =
        (a2 + 2.0 * ab + z2) - c2 * (1.0 / 12) + (a2 - 2.0 * ab + z2) * c2 * (1.0 / 144);
    return n2 > 0.0 ? n2 : 0.0;
}

static inline double vdot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

/* The rotation vector of a unit quaternion (the shorter arc). */
static inline Vec3 qlog(Quat r) {
    if (r.w < 0) {
        r.x = -r.x;
        r.y = -r.y;
        r.z = -r.z;
        r.w = -r.w;
    }
    double vn = sqrt(r.x * r.x + r.y * r.y + r.z * r.z), scale;
    if (vn < 0.05 * r.w) { /* 2 atan(t) / vn with t = vn / w */
        double t = vn / r.w;
        scale = 2.0 / r.w * atan_ratio(t * t);
    } else {
        scale = 2.0 * atan2(vn, r.w) / vn;
    }
    return vscale(vec3(r.x, r.y, r.z), scale);
}

/* The source at t (on source segment k >= lin_k0) in the frame of the work area. */
static inline Vec3 lin_source(const Source *S, const struct Work *W, double t, Py_ssize_t k) {
    const double *w = S->w + 3 * k;
    const double dt = t - S->s[k];
    return bch(vec3(w[0] * dt, w[1] * dt, w[2] * dt), W->lin_x[k - W->lin_k0]);
}

/* The work area's frame for the segment from (ta, qa), with the source keys up to kb in it;
 * 0 where a rotation is too far from the base for the series (or kb too far ahead). */
static int lin_frame(const Source *S, const Config *C, double ta, const double *qa,
                     Py_ssize_t ka, Py_ssize_t kb) {
    struct Work *W = C->work;
    const double th2 = W->lin_reach2;
    if (!W->lin_ok || memcmp(&W->lin_t, &ta, sizeof ta) != 0 ||
        memcmp(W->lin_qa, qa, sizeof W->lin_qa) != 0) {
        Py_ssize_t k;
        W->lin_a = src_at(S, C, ta, ka, &k);
        W->lin_ok = 1;
        W->lin_t = ta;
        memcpy(W->lin_qa, qa, sizeof W->lin_qa);
        W->lin_k0 = k;
        W->lin_have = 0;
        W->lin_xqa = qlog(qmul(load_q(qa), qconj(W->lin_a)));
        if (!(vnorm2(W->lin_xqa) <= th2)) W->lin_have = -1; /* (NaN too) */
    }
    if (W->lin_have < 0 || kb - W->lin_k0 > LINEAR_SPAN) return 0;
    while (W->lin_k0 + W->lin_have <= kb) {
        Vec3 x = qlog(qmul(src_q(S, W->lin_k0 + W->lin_have), qconj(W->lin_a)));
        if (!(vnorm2(x) <= th2)) return 0; /* (measured again by a later call: rare) */
        W->lin_x[W->lin_have] = x;
        W->lin_z[W->lin_have] = bch(W->lin_xqa, vscale(x, -1.0));
        W->lin_z2[W->lin_have] = vnorm2(W->lin_z[W->lin_have]);
        W->lin_have++;
    }
    return 1;
}

/* A trial of the key at tb (near source segment `hint`) for the segment from (ta, qa), by
 * the series: the value `candidate` proposes (before storage), then the certificate's
 * verdict within tol, each piece accepted by its Lipschitz or convex bound, or else by the
 * errors at its quarters (where branch and bound would look). Returns the largest error
 * measured (above tol for a failure: the first one found), which guesses the next trial's
 * length better than a bound, or NaN where the series does not apply: the trial is then
 * made exactly. The value's rotation vector relative to the frame goes to *value. Used only
 * for float32 keys played by slerp. */
static double linear_trial(const Source *S, const Config *C, double ta, const double *qa,
                           double tb, Py_ssize_t hint, Py_ssize_t ka, double tol,
                           Vec3 *value) {
    const Py_ssize_t n = S->n;
    const double *s = S->s;
    if (n < 2 || !(tb > ta)) return NAN;
    const Py_ssize_t kb = seg_of(S, tb, hint);
    if (!lin_frame(S, C, ta, qa, ka, kb)) return NAN;
    const struct Work *W = C->work;
    const Py_ssize_t k0 = W->lin_k0;
    const double T = tb - ta;
    const Vec3 xc = lin_source(S, W, tb, kb);
    if (!(vnorm2(xc) <= W->lin_reach2)) return NAN;
    Vec3 xe = xc;
    double e_end = 0.0; /* the error at tb (none on the curve) */
    if (C->fit) {
        /* candidate's fit: the on-curve chord E(u xc) a misses the source most at the first
         * key inside with the largest miss (or at the midpoint), and the value moves by
         * fit_shift times that miss (here to first order: the fit only proposes a value,
         * which the trial then measures by the series, and settle stores as it is). */
        Vec3 miss;
        double best = -1.0, u_best = 0.0;
        Py_ssize_t i_best = -1;
        int count = 0;
        if (kb - k0 <= 8) {
            /* Which miss is largest, to first order (x - u xc: the series' next terms turn
             * the miss and change its length by a share of order |x|^2 only). */
            for (Py_ssize_t k = k0; k + 1 < n - 1 && s[k + 1] < tb && count < 8; k++) {
                const Vec3 x = W->lin_x[k + 1 - k0];
                const double u = (s[k + 1] - ta) / T;
                double m2 = vnorm2(vec3(x.x - u * xc.x, x.y - u * xc.y, x.z - u * xc.z));
                if (m2 > best) {
                    best = m2;
                    i_best = k + 1 - k0;
                    u_best = u;
                }
                count++;
            }
        }
        if (count == 0) {
            double tm = 0.5 * (ta + tb);
            miss = bch(lin_source(S, W, tm, seg_of(S, tm, k0)), vscale(xc, -0.5));
        } else {
            const Vec3 x = W->lin_x[i_best];
            miss = vec3(x.x - u_best * xc.x, x.y - u_best * xc.y, x.z - u_best * xc.z);
        }
        /* The value: fit_shift times the miss (to first order) from the source at tb, and
         * its error there, by the series. */
        xe = vec3(xc.x + C->fit_shift * miss.x, xc.y + C->fit_shift * miss.y,
                  xc.z + C->fit_shift * miss.z);
        e_end = sqrt(bch_norm2(1.0, vnorm2(xe), -vdot(xe, xc), vnorm2(xc)));
    }
    *value = xe;
    /* The output E(u V) E(xqa) a, V the rotation from the key qa to the value. */
    const Vec3 xqa = W->lin_xqa;
    const Vec3 V = bch(xe, vscale(xqa, -1.0));
    const Vec3 om = vscale(V, 1.0 / T);
    const double v2 = vnorm2(V);
    double e_prev = sqrt(vnorm2(xqa));
    double worst = e_prev;
    if (!(e_prev <= tol)) return e_prev;
    Py_ssize_t k = k0;
    double tau_prev = ta;
    while (tau_prev < tb) {
        /* The error rotation at a source key x: E(u V) E(xqa) E(-x) = E(u V) E(z). */
        double tau, e;
        if (k + 1 < n && s[k + 1] < tb && s[k + 1] > tau_prev) {
            tau = s[k + 1];
            const Py_ssize_t i = k + 1 - k0;
            e = sqrt(bch_norm2((tau - ta) / T, v2, vdot(V, W->lin_z[i]), W->lin_z2[i]));
        } else {
            tau = tb;
            e = e_end;
        }
        const double *w = S->w + 3 * k;
        const double L = tau - tau_prev;
        double hi = e_prev > e ? e_prev : e;
        if (!(hi <= tol)) return hi;
        /* The Lipschitz bound (e_prev + e + d L) / 2 accepts the piece when d L is within
         * 2 tol - e_prev - e (compared squared: no square root in the usual case). */
        const double room = 2.0 * tol - e_prev - e;
        Vec3 dw = vec3(w[0] - om.x, w[1] - om.y, w[2] - om.z);
        const double d2 = vnorm2(dw);
        if (!(d2 * L * L <= room * room) &&
            !piece_convex(S, k, om.x, om.y, om.z, tau_prev, e_prev, tau, e, sqrt(d2), tol)) {
            /* Branch and bound refines such a piece towards its true maximum: here, the
             * largest error at its quarters (the error is smooth along it). */
            for (int q = 1; q <= 3; q++) {
                double t = tau_prev + 0.25 * q * L;
                Vec3 zq = bch(xqa, vscale(lin_source(S, W, t, k), -1.0));
                double eq = sqrt(bch_norm2((t - ta) / T, v2, vdot(V, zq), vnorm2(zq)));
                if (eq > hi) hi = eq;
            }
            if (!(hi <= tol)) return hi;
        }
        if (hi > worst) worst = hi; /* the value: the largest error measured */
        e_prev = e;
        tau_prev = tau;
        if (tau < tb && k < n - 2) k++;
    }
    return worst;
}

typedef struct {
    double t, e, where;
    double round; /* how far storage moved the key's value (see propose) */
    int pending;  /* e and where are not known yet: finish_found gives them */
    int approx;   /* a linearized trial's: value and certificate not computed yet */
} Found;

/* A Found whose value a decide-mode trial left pending: its certified error and where. */
static void finish_found(const Source *S, const Config *C, Found *f) {
    if (!f->pending) return;
    f->e = finish_trial(S, C->work->kept, &f->where);
    f->pending = 0;
}

/* Propose the key at tb (near source segment `hint`) for the segment from (ta, qa), into qb,
 * and certify it within tol; if it passes, it becomes *good, its value copied to qt.
 * Returns the certified error. */
static double try_key(const Source *S, const Config *C, double ta, const double *qa,
                      double tb, Py_ssize_t hint, Py_ssize_t ka, double tol, double *qb,
                      double *qt, Found *good) {
    double where;
    propose(S, C, ta, tb, C->fit, hint, qa, qb);
    double e = check(S, C, ta, qa, tb, qb, ka, tol, C->max_step, &where);
    if (e <= tol) {
        good->t = tb;
        good->e = e;
        good->where = where;
        good->round = take_rounding(S, C, qb);
        good->pending = 0;
        good->approx = 0;
        memcpy(qt, qb, (size_t)S->width * sizeof(double));
    }
    return e;
}

/* try_key for a search that needs only pass or fail (and a failure's value): with a work
 * area, rotations are certified in decide mode, and a pass may leave its value pending
 * (good->pending; finish_found gives it). With C->linear, by linear_trial where it applies:
 * a pass then leaves good->approx (its value and certificate are made at the search's end,
 * by breakpoint_search). */
static double try_decide(const Source *S, const Config *C, double ta, const double *qa,
                         double tb, Py_ssize_t hint, Py_ssize_t ka, double tol, double *qb,
                         double *qt, Found *good) {
    struct Work *W = C->work;
    if (!W || C->kind != ROTATION) return try_key(S, C, ta, qa, tb, hint, ka, tol, qb, qt, good);
    if (C->linear) {
        Vec3 value;
        double e = linear_trial(S, C, ta, qa, tb, hint, ka, tol, &value);
        if (!isnan(e)) {
            if (e <= tol) {
                good->t = tb;
                good->e = e;
                good->where = tb;
                good->round = 0.0;
                good->pending = 0;
                good->approx = 1;
                W->lin_passed = value;
            }
            return e;
        }
    }
    double where;
    propose(S, C, ta, tb, C->fit, hint, qa, qb);
    double e = check_trial(S, C, ta, qa, tb, qb, ka, tol, C->max_step, W->cur, &where);
    if (e <= tol) {
        good->t = tb;
        good->e = e;
        good->where = where;
        good->round = take_rounding(S, C, qb);
        good->pending = W->cur->count > 0;
        good->approx = 0;
        if (good->pending) {
            Trial *t = W->kept;
            W->kept = W->cur;
            W->cur = t;
        }
        memcpy(qt, qb, (size_t)S->width * sizeof(double));
    }
    return e;
}

/* The key a search ended on, settled: where a linearized trial passed it, its value is
 * stored (E(x) a as float32, into qt) and certified exactly; a value a decide-mode trial
 * left pending is computed. Returns 0 where the linearized key does not certify (the
 * caller then searches again with exact trials), else 1. */
static int settle(const Source *S, const Config *C, double ta, const double *qa, Py_ssize_t ka,
                  double tol, double *qt, Found *good) {
    if (good->approx) {
        struct Work *W = C->work;
        Vec3 x = W->lin_passed;
        Quat q = exp_apply(x.x, x.y, x.z, 1.0, W->lin_a);
        encode_rot(C, q, prev_quat(S, C, ta, ka, qa), qa, qt);
        W->pre = q;
        good->round = take_rounding(S, C, qt);
        good->e = check(S, C, ta, qa, good->t, qt, ka, tol, C->max_step, &good->where);
        good->approx = 0;
        if (!(good->e <= tol)) return 0;
    }
    finish_found(S, C, good);
    return 1;
}

/* Dense sources: find the segment end in continuous time directly, from the previous
 * segment's length `guess`, with the error's power-law growth (e ~ L^k) as the model. At
 * most 4 trials (try_decide); returns whether a segment certified (settled: see settle),
 * with its value in qt. */
static int continuous_search(const Source *S, const Config *C, double ta, const double *qa,
                             double guess, double end, double tol, Py_ssize_t ka, double *qb,
                             double *qt, Found *found) {
    double lo_l = 0.0, lo_e = 0.0, hi_l = INFINITY, hi_e = INFINITY;
    double length = guess;
    int ok = 0;
    for (int it = 0; it < 4; it++) {
        double tb = key_time(S, C, ta, fmin(ta + length, end));
        length = tb - ta;
        double e = try_decide(S, C, ta, qa, tb, ka, ka, tol, qb, qt, found);
        if (e <= tol) {
            ok = 1;
            lo_l = length;
            lo_e = e;
            if (tb >= end) break;
        } else {
            hi_l = length;
            hi_e = e;
        }
        if (isfinite(hi_l) && lo_l > 0.0 && hi_l - lo_l <= 0.05 * lo_l) break;
        /* Next length: where the power law through the known points reaches 0.98 tol. */
        double target = 0.98 * tol, nxt;
        if (lo_l > 0.0 && isfinite(hi_l) && isfinite(hi_e) && lo_e > 0.0 && hi_e > lo_e) {
            double k = log(hi_e / lo_e) / log(hi_l / lo_l);
            k = fmin(fmax(k, 1.0), 4.0);
            nxt = lo_l * pow(target / lo_e, 1.0 / k);
            nxt = fmin(fmax(nxt, lo_l + 0.1 * (hi_l - lo_l)), lo_l + 0.9 * (hi_l - lo_l));
        } else if (lo_l > 0.0) { /* only passes so far: grow */
            double ratio = lo_e > 0.0 ? sqrt(target / lo_e) : 1.5;
            nxt = lo_l * fmin(fmax(ratio, 1.05), 1.5);
            if (isfinite(hi_l)) nxt = fmin(nxt, 0.5 * (lo_l + hi_l));
        } else { /* only failures so far: shrink */
            double ratio = isfinite(hi_e) ? sqrt(target / hi_e) : 0.5;
            nxt = hi_l * fmin(fmax(ratio, 0.5), 0.95);
        }
        length = nxt;
    }
    return ok && settle(S, C, ta, qa, ka, tol, qt, found);
}

/* The next key for sparse sources: search the source breakpoints from the previous
 * segment's length `*span`, galloping up or down, binary search in the bracket, then a few
 * steps in continuous time inside the next source interval. When nothing certifies, the key
 * goes on the source at the next breakpoint. The value goes to qt; *span is updated.
 * Returns 0 where the key a linearized trial chose does not certify exactly (the caller then
 * searches again with exact trials), else 1. */
static int breakpoint_search(const Source *S, const Config *C, double ta, const double *qa,
                             Py_ssize_t ka, Py_ssize_t *span, double tol, double *qb,
                             double *qt, Found *found) {
    const Py_ssize_t n = S->n;
    const double *s = S->s;
    Py_ssize_t j0 = ka + 1; /* the first breakpoint strictly after ta */
    while (j0 < n - 1 && s[j0] <= ta) j0++;
    Found good = {-1.0, 0.0, ta};
    Py_ssize_t j_ok = -1, j_fail = n, j_hi = -1;
    double e_fail = INFINITY;
    Py_ssize_t j = j0 + *span - 1;
    if (j > n - 1) j = n - 1;
    Py_ssize_t step = 1;
    for (;;) {
        double e =
            try_decide(S, C, ta, qa, key_time(S, C, ta, s[j]), j - 1, ka, tol, qb, qt, &good);
        if (e <= tol) {
            j_ok = j;
            if (j == n - 1 || j_fail < n) break;
            j = j + step < n - 1 ? j + step : n - 1;
        } else {
            j_fail = j;
            e_fail = e;
            if (j_ok >= 0 || j == j0) break;
            j = j - step > j0 ? j - step : j0;
        }
        step *= 2;
    }
    if (j_ok >= 0 && j_fail < n) {
        Py_ssize_t lo = j_ok, hi = j_fail;
        while (hi - lo > 2) { /* (the last two intervals: by regula falsi below) */
            Py_ssize_t mid = (lo + hi) / 2;
            double e = try_decide(S, C, ta, qa, key_time(S, C, ta, s[mid]), mid - 1, ka, tol, qb,
                                  qt, &good);
            if (e <= tol) {
                lo = mid;
            } else {
                hi = mid;
                e_fail = e;
            }
        }
        j_ok = lo;
        j_hi = hi;
    }
    if (j_ok < n - 1) {
        /* Continuous time up to the failing breakpoint (one or two source intervals on);
         * it gains at most two, so fewer steps when the segment already spans many. */
        int steps = (j_ok - j0 < 4) ? C->bisect_steps
                                    : (C->bisect_steps < 2 ? C->bisect_steps : 2);
        double lo_t = j_ok >= 0 ? good.t : ta;
        double hi_t = j_ok >= 0 ? s[j_hi > 0 ? j_hi : j_ok + 1] : s[j0];
        /* Regula falsi on the error minus tol, with the Illinois rule (an end kept twice
         * in a row has its distance from tol halved, so that both ends close in), until
         * the bracket is 2^-(steps + 1) of the interval after the last passing breakpoint,
         * in at most steps + 2 trials (two more across two intervals). Bisection took all
         * `steps` to get within 2^-steps; this takes about half as many, and finds keys a
         * little farther on. (The first guess uses the last pass's error: its value now.) */
        if (steps > 0 && j_ok >= 0 && isfinite(e_fail)) finish_found(S, C, &good);
        double e_lo = good.e, e_hi = e_fail;
        const double close = ldexp(j_ok >= 0 ? s[j_ok + 1] - lo_t : hi_t - lo_t, -steps - 1);
        const int trials = steps + (j_hi > j_ok + 1 ? 4 : 2);
        int kept = 0; /* > 0: lo moved that many times in a row; < 0: hi did */
        for (int it = 0; it < trials && hi_t - lo_t > close; it++) {
            double frac = 0.5;
            if (j_ok >= 0 && e_lo <= tol && e_hi > tol && isfinite(e_hi)) {
                frac = (tol - e_lo) / (e_hi - e_lo);
                frac = fmin(fmax(frac, 0.01), 0.99);
            }
            double mid_t = key_time(S, C, ta, lo_t + frac * (hi_t - lo_t));
            if (mid_t >= hi_t || mid_t <= lo_t) break;
            double e = try_decide(S, C, ta, qa, mid_t, ka, ka, tol, qb, qt, &good);
            if (e <= tol) {
                lo_t = mid_t;
                e_lo = e;
                kept = kept > 0 ? kept + 1 : 1;
                if (kept >= 2) e_hi = tol + 0.5 * (e_hi - tol);
            } else {
                hi_t = mid_t;
                e_hi = e;
                kept = kept < 0 ? kept - 1 : -1;
                if (kept <= -2) e_lo = tol - 0.5 * (tol - e_lo);
            }
        }
        if (good.t <= ta) {
            /* Nothing certified: the next breakpoint, on the source. */
            good.t = next_time(ta, s[j0]); /* exact, also off the time lattice */
            propose(S, C, ta, good.t, 0, j0 - 1, qa, qt);
            good.round = take_rounding(S, C, qt);
            good.e = check(S, C, ta, qa, good.t, qt, ka, INFINITY, INFINITY, &good.where);
            good.pending = 0;
        }
    }
    if (!settle(S, C, ta, qa, ka, tol, qt, &good)) return 0;
    *found = good;
    *span = j_ok >= 0 ? (j_ok - j0 + 1 > 1 ? j_ok - j0 + 1 : 1) : 1;
    return 1;
}

/* One greedy step from (ta, qa): the farthest certified next key, into qt and *f. */
static void step(const Source *S, const Config *C, double ta, const double *qa, Py_ssize_t ka,
                 Py_ssize_t *span, double prev_len, double end, double tol, double *qb,
                 double *qt, Found *f) {
    f->t = ta;
    f->e = 0.0;
    f->where = ta;
    f->round = 0.0;
    if (*span >= 8 && prev_len > 0.0 &&
        continuous_search(S, C, ta, qa, prev_len, end, tol, ka, qb, qt, f)) {
        *span = seg_of(S, f->t, ka) - ka;
        if (*span < 1) *span = 1;
        return;
    }
    const Py_ssize_t span0 = *span;
    if (breakpoint_search(S, C, ta, qa, ka, span, tol, qb, qt, f)) return;
    /* The linearized search ended on a key that does not certify: search exactly. */
    Config exact = *C;
    exact.linear = 0;
    *span = span0;
    breakpoint_search(S, &exact, ta, qa, ka, span, tol, qb, qt, f);
}

typedef struct {
    double *times;
    double *vals;
    Py_ssize_t m;
    double worst, worst_t;
    double rounding; /* the largest move of a kept key's value by storage */
} Placement;

/* Fewest-keys greedy placement of output keys in continuous time (see _certify.py).
 * Returns 0, or -1 when out of memory (out is then freed). */
static int greedy(const Source *S, const Config *C, double tol, Placement *out) {
    const Py_ssize_t n = S->n, wd = S->width;
    const size_t bytes = (size_t)wd * sizeof(double);
    Py_ssize_t cap = 2 * n + 2;
    double *times = malloc((size_t)cap * sizeof(double));
    double *vals = malloc((size_t)cap * bytes);
    double *qa = malloc(5 * bytes);
    if (!times || !vals || !qa) {
        free(times);
        free(vals);
        free(qa);
        return -1;
    }
    double *qb = qa + wd, *qt = qa + 2 * wd, *q1 = qa + 3 * wd, *q2 = qa + 4 * wd;
    propose(S, C, S->s[0], S->s[0], 0, 0, NULL, qa);
    double ta = S->s[0];
    times[0] = ta;
    memcpy(vals, qa, bytes);
    out->times = times;
    out->vals = vals;
    out->m = 1;
    out->worst = 0.0;
    out->worst_t = ta;
    out->rounding = take_rounding(S, C, qa);
    const double first_round = out->rounding;
    if (n == 1) {
        free(qa);
        return 0;
    }
    double t0;
    double e0 = constant_error(S, C, qa, tol, &t0);
    if (e0 <= tol) {
        out->worst = e0;
        out->worst_t = t0;
        free(qa);
        return 0;
    }
    Py_ssize_t m = 1, ka = 0, span = 1;
    double end = S->s[n - 1], prev_len = 0.0;
    Config trial = *C, plain = *C;
    plain.fit = 0;
    plain.lookahead = 0;
    /* With a codec: when no next key certifies from a fitted key, that key is placed again
     * without a fit (on the curve) before going on; each key's error is kept to recompute
     * the worst. (Float32 keys keep the placement they always had.) */
    const int retry = C->vcodec != VALUE_FLOAT32 || C->tstep > 0.0 || C->tsnap > 0.0;
    double *kerr = retry ? malloc((size_t)cap * 3 * sizeof(double)) : NULL;
    char *unfitted = retry ? calloc((size_t)cap, 1) : NULL;
    if (retry && (!kerr || !unfitted)) {
        free(kerr);
        free(unfitted);
        free(times);
        free(vals);
        free(qa);
        return -1;
    }
    if (retry) {
        kerr[0] = 0.0;
        kerr[1] = ta;
        kerr[2] = first_round;
    }
    while (ta < end) {
        /* Room for the key this step adds (m is its index; a backup reuses a slot). */
        if (m >= cap) {
            cap *= 2;
            double *nt = realloc(times, (size_t)cap * sizeof(double));
            if (nt) times = nt;
            double *nv = nt ? realloc(vals, (size_t)cap * bytes) : NULL;
            if (nv) vals = nv;
            double *ne = nv && retry ? realloc(kerr, (size_t)cap * 3 * sizeof(double)) : NULL;
            if (ne) kerr = ne;
            char *nu = ne ? realloc(unfitted, (size_t)cap) : NULL;
            if (nu) unfitted = nu;
            if (!nt || !nv || (retry && (!ne || !nu))) {
                free(times);
                free(vals);
                free(qa);
                free(kerr);
                free(unfitted);
                return -1;
            }
        }
        ka = seg_of(S, ta, ka);
        Found f;
        if (retry && m >= 2 && !unfitted[m - 1]) {
            step(S, C->lookahead ? &plain : C, ta, qa, ka, &span, prev_len, end, tol, qb, qt,
                 &f);
            if (!(f.e <= tol)) {
                /* Back up: the previous key again, on the curve. */
                m--;
                ta = times[m - 1];
                memcpy(qa, vals + wd * (m - 1), bytes);
                ka = seg_of(S, ta, ka);
                span = 1;
                prev_len = m >= 2 ? ta - times[m - 2] : 0.0;
                step(S, &plain, ta, qa, ka, &span, prev_len, end, tol, qb, qt, &f);
                unfitted[m] = 1;
            } else if (C->lookahead) {
                /* The plain step certified: now the lookahead's choice from here. */
                goto search;
            }
        } else {
        search:
            if (retry) unfitted[m] = 0;
        if (!C->lookahead) {
            step(S, C, ta, qa, ka, &span, prev_len, end, tol, qb, qt, &f);
        } else {
            /* Each fit, judged by how far the following (plain) step then reaches; ties go
             * to the smaller error. */
            double best_reach = -INFINITY, best_e = INFINITY;
            Py_ssize_t best_span = span;
            for (size_t i = 0; i < N_LOOKAHEAD; i++) {
                Found f1, f2;
                Py_ssize_t span1 = span, span2;
                trial.fit_shift = LOOKAHEAD_SHIFTS[i];
                step(S, &trial, ta, qa, ka, &span1, prev_len, end, tol, qb, q1, &f1);
                double reach = INFINITY;
                if (f1.t < end) {
                    span2 = span1;
                    step(S, C, f1.t, q1, seg_of(S, f1.t, ka), &span2, f1.t - ta, end, tol, qb,
                         q2, &f2);
                    reach = f2.t;
                }
                if (reach > best_reach || (reach == best_reach && f1.e < best_e)) {
                    best_reach = reach;
                    best_e = f1.e;
                    best_span = span1;
                    f = f1;
                    memcpy(qt, q1, bytes);
                }
            }
            span = best_span;
        }
        }
        prev_len = f.t - ta;
        times[m] = f.t;
        memcpy(vals + wd * m, qt, bytes);
        if (retry) {
            kerr[3 * m] = f.e;
            kerr[3 * m + 1] = f.where;
            kerr[3 * m + 2] = f.round;
            if (m + 1 < cap) unfitted[m + 1] = 0;
        }
        m++;
        if (!retry && f.e > out->worst) {
            out->worst = f.e;
            out->worst_t = f.where;
        }
        if (!retry && f.round > out->rounding) out->rounding = f.round;
        ta = f.t;
        memcpy(qa, qt, bytes);
    }
    if (retry) {
        for (Py_ssize_t i = 1; i < m; i++) {
            if (kerr[3 * i] > out->worst) {
                out->worst = kerr[3 * i];
                out->worst_t = kerr[3 * i + 1];
            }
            if (kerr[3 * i + 2] > out->rounding) out->rounding = kerr[3 * i + 2];
        }
    }
    out->times = times;
    out->vals = vals;
    out->m = m;
    free(qa);
    free(kerr);
    free(unfitted);
    return 0;
}

/* -- dense proxies of curved sources ------------------------------------------------------ */
/* A curved source (CUBICSPLINE, squad) is replaced by a piecewise geodesic / piecewise line
 * through points on it ("proxy"), dense enough that each piece's chord is within a given
 * distance of the curve at the middle and quarters of each piece. */
enum { CURVE_HERMITE = 0, CURVE_SQUAD = 1 };

typedef struct {
    int kind;
    int rotation;         /* normalize Hermite results (glTF CUBICSPLINE rotations) */
    Py_ssize_t n, width;
    const double *t;      /* (n,) key times */
    const double *cubic;  /* Hermite: (n, 3, width) in-tangent, value, out-tangent */
    const double *q;      /* squad: (n, 4) sign-fixed unit keys */
    const double *a, *b;  /* squad: (n-1, 4) control points */
} Curve;

static inline double sinc(double x) { return x == 0.0 ? 1.0 : sin(x) / x; }

/* Slerp along the stored signs (no shortest-arc flip), as quat.slerp(shortest=False). */
static inline Quat slerp_stored(Quat a, Quat b, double u) {
    if (u == 0.0) return a;
    if (u == 1.0) return b;
    double dx = a.x - b.x, dy = a.y - b.y, dz = a.z - b.z, dw = a.w - b.w;
    double sx = a.x + b.x, sy = a.y + b.y, sz = a.z + b.z, sw = a.w + b.w;
    double phi = 2.0 * atan2(sqrt(dx * dx + dy * dy + dz * dz + dw * dw),
                             sqrt(sx * sx + sy * sy + sz * sz + sw * sw));
    double inv_s = 1.0 / sinc(phi);
    double w0 = (1.0 - u) * sinc((1.0 - u) * phi) * inv_s, w1 = u * sinc(u * phi) * inv_s;
    Quat r = {a.x * w0 + b.x * w1, a.y * w0 + b.y * w1, a.z * w0 + b.z * w1,
              a.w * w0 + b.w * w1};
    double nrm = sqrt(qdot(r, r));
    r.x /= nrm;
    r.y /= nrm;
    r.z /= nrm;
    r.w /= nrm;
    return r;
}

/* The curve at time t, from key interval i or its neighbour holding t (clamped at the
 * ends, as glTF does). Returns 0, or -1 where it is undefined: squad through opposite
 * points, or a
 * rotation of zero length (the caller reports it). */
static int curve_eval(const Curve *C, Py_ssize_t i, double t, double *out) {
    /* A float32-rounded time may fall just outside interval i: use the interval holding it. */
    while (i + 2 < C->n && t > C->t[i + 1]) i++;
    while (i > 0 && t < C->t[i]) i--;
    double td = C->t[i + 1] - C->t[i];
    double u = (t - C->t[i]) / td;
    if (u < 0.0) u = 0.0;
    else if (u > 1.0) u = 1.0;
    if (C->kind == CURVE_SQUAD) {
        Quat p = slerp_stored(load_q(C->q + 4 * i), load_q(C->q + 4 * i + 4), u);
        Quat c = slerp_stored(load_q(C->a + 4 * i), load_q(C->b + 4 * i), u);
        Quat r = slerp_stored(p, c, 2.0 * u * (1.0 - u));
        out[0] = r.x;
        out[1] = r.y;
        out[2] = r.z;
        out[3] = r.w;
        /* p and c opposite (keys flipping 180 degrees back and forth): no arc between them. */
        return isfinite(r.x + r.y + r.z + r.w) ? 0 : -1;
    }
    const Py_ssize_t wd = C->width;
    const double *k0 = C->cubic + 3 * wd * i, *k1 = k0 + 3 * wd;
    double s2 = u * u, s3 = s2 * u;
    double h00 = 2.0 * s3 - 3.0 * s2 + 1.0, h10 = td * (s3 - 2.0 * s2 + u);
    double h01 = -2.0 * s3 + 3.0 * s2, h11 = td * (s3 - s2);
    double nrm2 = 0.0;
    for (Py_ssize_t c = 0; c < wd; c++) {
        out[c] = h00 * k0[wd + c] + h10 * k0[2 * wd + c] + h01 * k1[wd + c] + h11 * k1[c];
        nrm2 += out[c] * out[c];
    }
    if (C->rotation) {
        double nrm = sqrt(nrm2);
        if (!(nrm >= 1e-12) || !isfinite(nrm)) return -1;
        for (Py_ssize_t c = 0; c < wd; c++) out[c] /= nrm;
    }
    return 0;
}

/* Distance between the chord midpoint of (a, b) and the curve point m: the rotation angle for
 * rotations (the geodesic midpoint of sign-consistent unit quaternions is (a+b)/|a+b|), the
 * Euclidean distance for vectors. */
static inline double chord_miss(const double *a, const double *b, const double *m,
                                Py_ssize_t wd, int rotation) {
    if (rotation) {
        Quat c = {a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]};
        double nrm = sqrt(qdot(c, c));
        c.x /= nrm;
        c.y /= nrm;
        c.z /= nrm;
        c.w /= nrm;
        return angle_between(c, load_q(m));
    }
    double acc = 0.0;
    for (Py_ssize_t c = 0; c < wd; c++) {
        double d = 0.5 * (a[c] + b[c]) - m[c];
        acc += d * d;
    }
    return sqrt(acc);
}

/* chord_miss at the fraction f of the chord (the middle: chord_miss itself). */
static inline double chord_miss_at(const double *a, const double *b, const double *m, double f,
                                   Py_ssize_t wd, int rotation) {
    if (f == 0.5) return chord_miss(a, b, m, wd, rotation);
    if (rotation) return angle_between(slerp_stored(load_q(a), load_q(b), f), load_q(m));
    double acc = 0.0;
    for (Py_ssize_t c = 0; c < wd; c++) {
        double d = (1.0 - f) * a[c] + f * b[c] - m[c];
        acc += d * d;
    }
    return sqrt(acc);
}

static inline void hemisphere(double *q, const double *ref) {
    if (q[0] * ref[0] + q[1] * ref[1] + q[2] * ref[2] + q[3] * ref[3] < 0)
        for (int c = 0; c < 4; c++) q[c] = -q[c];
}

typedef struct {
    double *times, *vals;
    Py_ssize_t m, cap;
    Py_ssize_t limit; /* most points ever held (capacity never grows past it) */
} Growable;

static int grow_push(Growable *g, double t, const double *v, Py_ssize_t wd) {
    if (g->m >= g->cap) {
        if (g->m >= g->limit) return -1;
        Py_ssize_t cap = g->cap < g->limit / 2 - 8 ? g->cap * 2 + 16 : g->limit;
        double *nt = realloc(g->times, (size_t)cap * sizeof(double));
        if (!nt) return -1;
        g->times = nt;
        double *nv = realloc(g->vals, (size_t)cap * (size_t)wd * sizeof(double));
        if (!nv) return -1;
        g->vals = nv;
        g->cap = cap;
    }
    g->times[g->m] = t;
    memcpy(g->vals + wd * g->m, v, (size_t)wd * sizeof(double));
    g->m++;
    return 0;
}

/* Proxy of the curve: per key interval, m = 4 uniform pieces at first; while a piece's
 * chord misses the curve at its midpoint by more than `miss`, m grows (at least doubling,
 * or straight to the count the h^2 growth of chord error predicts), up to `max_pieces`.
 * Point times are float32 (as output keys are) and the curve is evaluated at those times;
 * rotations come out unit and sign-continuous. Returns 0, -1 out of memory, -2 where the
 * curve is undefined (see curve_eval), that time in *undefined_at, or -3 when the points
 * would exceed out->limit (nothing beyond it is allocated), the start of the key interval
 * that would exceed it in *undefined_at; *worst is the largest midpoint miss kept. */
static int dense_proxy(const Curve *C, double miss, Py_ssize_t max_pieces, Growable *out,
                       double *worst, double *undefined_at) {
    const Py_ssize_t wd = C->width;
    double *pts = malloc((size_t)(max_pieces + 1) * (size_t)wd * sizeof(double));
    double *ts = malloc((size_t)(max_pieces + 1) * sizeof(double));
    double *mid = malloc((size_t)wd * sizeof(double));
    int rc = 0;
    *worst = 0.0;
    if (!pts || !ts || !mid) {
        rc = -1;
        goto done;
    }
    double t0 = (double)(float)C->t[0];
    if (curve_eval(C, 0, t0, pts) < 0) {
        *undefined_at = t0;
        rc = -2;
        goto done;
    }
    if (grow_push(out, t0, pts, wd) < 0) {
        rc = -1;
        goto done;
    }
    for (Py_ssize_t i = 0; i + 1 < C->n; i++) {
        double ta = C->t[i], tb = C->t[i + 1];
        Py_ssize_t m = 4;
        Py_ssize_t count = 0;
        double dev = 0.0;
        for (;;) {
            /* Points j = 0..m at float32 times, duplicates (very short intervals) dropped;
             * j = 0 is the last point already emitted. */
            ts[0] = out->times[out->m - 1];
            memcpy(pts, out->vals + wd * (out->m - 1), (size_t)wd * sizeof(double));
            count = 1;
            for (Py_ssize_t j = 1; j <= m; j++) {
                double t = j == m ? tb : ta + (double)j / (double)m * (tb - ta);
                t = (double)(float)t;
                if (t <= ts[count - 1]) continue;
                ts[count] = t;
                if (curve_eval(C, i, t, pts + wd * count) < 0) {
                    *undefined_at = t;
                    rc = -2;
                    goto done;
                }
                if (C->rotation) hemisphere(pts + wd * count, pts + wd * (count - 1));
                count++;
            }
            dev = 0.0;
            for (Py_ssize_t j = 0; j + 1 < count; j++) {
                /* The miss at the middle and the quarters of each piece (a curve that
                 * turns sharply near a key can bulge off the middle: squad after a very
                 * short key interval), and on the pieces next to the keys also at
                 * fractions 2^-k of the piece from the key, k = 3..10 (where the next or
                 * previous interval is short, squad can swing in the last thousandth of
                 * an interval: a bulge the quarters of even a fine piece miss). */
                const int first = j == 0, last = j + 2 == count;
                const int near_first = first ? 8 : 0, near_last = last ? 8 : 0;
                for (int q = 1; q <= 3 + near_first + near_last; q++) {
                    double f;
                    if (q <= 3)
                        f = 0.25 * q;
                    else if (q <= 3 + near_first)
                        f = ldexp(1.0, -(q - 1)); /* 2^-3 .. 2^-10 */
                    else
                        f = 1.0 - ldexp(1.0, -(q - near_first - 1)); /* 1 - 2^-3 .. */
                    double tm = f == 0.5 ? 0.5 * (ts[j] + ts[j + 1])
                                         : ts[j] + f * (ts[j + 1] - ts[j]);
                    if (curve_eval(C, i, tm, mid) < 0) {
                        *undefined_at = tm;
                        rc = -2;
                        goto done;
                    }
                    if (C->rotation) hemisphere(mid, pts + wd * j);
                    double e = chord_miss_at(pts + wd * j, pts + wd * (j + 1), mid, f, wd,
                                             C->rotation);
                    if (e > dev) dev = e;
                }
            }
            if (dev <= miss || m >= max_pieces) break;
            /* Chord error grows like h^2: aim at 0.8 miss in one step when it is far. */
            double want = ceil((double)m * sqrt(dev / (0.8 * miss)));
            Py_ssize_t next = want > (double)(2 * m) ? (Py_ssize_t)fmin(want, 1e9) : 2 * m;
            m = next < max_pieces ? next : max_pieces;
        }
        if (dev > *worst) *worst = dev;
        if (count - 1 > out->limit - out->m) {
            *undefined_at = ta;
            rc = -3;
            goto done;
        }
        for (Py_ssize_t j = 1; j < count; j++)
            if (grow_push(out, ts[j], pts + wd * j, wd) < 0) {
                rc = -1;
                goto done;
            }
    }
done:
    free(pts);
    free(ts);
    free(mid);
    return rc;
}

/* -- Python bindings ----------------------------------------------------------------------- */
#define MAX_BUFFERS 27
#define NDOUBLES(view) ((view).len / (Py_ssize_t)sizeof(double))

/* The array arguments of one call, as C-contiguous float64 buffer views. */
typedef struct {
    Py_buffer view[MAX_BUFFERS];
    int count;
} Buffers;

static void release(Buffers *B) {
    for (int i = 0; i < B->count; i++) PyBuffer_Release(&B->view[i]);
    B->count = 0;
}

/* Views of objs[0..count-1], writable where `writable` has a 'w'; on failure none is kept. */
static int take(Buffers *B, int count, PyObject *const *objs, const char *writable) {
    B->count = 0;
    for (int i = 0; i < count; i++) {
        int flags = PyBUF_C_CONTIGUOUS | (writable[i] == 'w' ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(objs[i], &B->view[i], flags) < 0) {
            release(B);
            return -1;
        }
        B->count++;
        if (B->view[i].len % (Py_ssize_t)sizeof(double) != 0) {
            PyErr_Format(PyExc_ValueError, "argument %d: expected float64 data", i + 1);
            release(B);
            return -1;
        }
    }
    return 0;
}

/* Release the views and raise ValueError(message) (or keep the pending error if NULL). */
static PyObject *fail(Buffers *B, const char *message) {
    if (message) PyErr_SetString(PyExc_ValueError, message);
    release(B);
    return NULL;
}

/* A Source over (s, p, w) views; w is NULL for vectors. Returns -1 on inconsistent sizes. */
static int make_source(Source *S, const Py_buffer *s, const Py_buffer *p, const Py_buffer *w,
                       Py_ssize_t width) {
    S->n = NDOUBLES(*s);
    S->width = width;
    S->s = (const double *)s->buf;
    S->p = (const double *)p->buf;
    S->w = w ? (const double *)w->buf : NULL;
    return S->n < 1 || width < 1 || NDOUBLES(*p) != S->n * width ||
                   (w && NDOUBLES(*w) != 3 * (S->n - 1))
               ? -1
               : 0;
}

/* The common start of greedy and certify_output: read-only views of objs (s, p, w first)
 * and the Source over them. Returns -1 with an exception set and no view kept. */
static int source_args(Buffers *B, int count, PyObject *const *objs, int kind,
                       Py_ssize_t width, const char *who, Source *S) {
    if ((kind != ROTATION && kind != VECTOR) || (kind == ROTATION && width != 4)) {
        PyErr_Format(PyExc_ValueError, "%s: bad kind or width", who);
        return -1;
    }
    if (take(B, count, objs, "------") < 0) return -1;
    if (make_source(S, &B->view[0], &B->view[1], kind == ROTATION ? &B->view[2] : NULL,
                    width) < 0) {
        PyErr_Format(PyExc_ValueError, "%s: source arrays of inconsistent sizes", who);
        release(B);
        return -1;
    }
    return 0;
}

static PyObject *placement_result(Placement *pl, Py_ssize_t width) {
    PyObject *t = PyByteArray_FromStringAndSize((const char *)pl->times,
                                                pl->m * (Py_ssize_t)sizeof(double));
    PyObject *v = PyByteArray_FromStringAndSize(
        (const char *)pl->vals, pl->m * width * (Py_ssize_t)sizeof(double));
    free(pl->times);
    free(pl->vals);
    if (!t || !v) {
        Py_XDECREF(t);
        Py_XDECREF(v);
        return NULL;
    }
    return Py_BuildValue("NNddd", t, v, pl->worst, pl->worst_t, pl->rounding);
}

/* source_rates(s, p, w_out): per-segment spatial angular velocity (rad/s) into w_out. */
static PyObject *py_source_rates(PyObject *self, PyObject *args) {
    PyObject *objs[3];
    if (!PyArg_ParseTuple(args, "OOO", &objs[0], &objs[1], &objs[2])) return NULL;
    Buffers B;
    if (take(&B, 3, objs, "--w") < 0) return NULL;
    Py_ssize_t n = NDOUBLES(B.view[0]);
    if (NDOUBLES(B.view[1]) != 4 * n || NDOUBLES(B.view[2]) != 3 * (n > 0 ? n - 1 : 0))
        return fail(&B, "source_rates: inconsistent sizes");
    const double *sv = B.view[0].buf, *pv = B.view[1].buf;
    double *wv = B.view[2].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k + 1 < n; k++)
        rate(load_q(pv + 4 * k), load_q(pv + 4 * k + 4), sv[k + 1] - sv[k], wv + 3 * k,
             wv + 3 * k + 1, wv + 3 * k + 2);
    Py_END_ALLOW_THREADS
    release(&B);
    Py_RETURN_NONE;
}

/* interp.segment_index for one time t of n >= 2 strictly increasing times s: t clamped to
 * [s[0], s[n-1]], the last interval starting at or before it (the last one at s[n-1]; NaN
 * gives the last, as searchsorted puts it), and its parameter *u in [0, 1]. */
static inline Py_ssize_t segment_at(const double *s, Py_ssize_t n, double t, double *u) {
    double tc = t;
    if (tc < s[0]) tc = s[0];
    if (tc > s[n - 1]) tc = s[n - 1];
    Py_ssize_t i = n - 2;
    if (!isnan(tc)) {
        Py_ssize_t lo = 0, hi = n; /* the count of s <= tc, by bisection */
        while (lo < hi) {
            Py_ssize_t mid = lo + (hi - lo) / 2;
            if (s[mid] <= tc) lo = mid + 1;
            else hi = mid;
        }
        i = lo - 1;
        if (i < 0) i = 0;
        if (i > n - 2) i = n - 2;
    }
    double v = (tc - s[i]) / (s[i + 1] - s[i]);
    if (v < 0.0) v = 0.0;
    if (v > 1.0) v = 1.0;
    *u = v;
    return i;
}

/* Whether n >= 2 times are strictly increasing and finite. */
static int increasing(const double *s, Py_ssize_t n) {
    int ok = isfinite(s[0]);
    for (Py_ssize_t k = 0; ok && k + 1 < n; k++) ok = s[k + 1] > s[k] && isfinite(s[k + 1]);
    return ok;
}

/* sample_linear(rotation, s, v, t, out) -> ok: glTF LINEAR sampling as interp does it
 * (interp.segment_index: each t clamped to [s[0], s[n-1]], its interval the last one
 * starting at or before it), into out (m, k) for keys v (n, k):
 * - vectors (rotation 0): (1 - u) v_i + u v_{i+1}, interp.sample_linear's two-term form
 *   (exact at both keys);
 * - rotations (rotation 1, k = 4): interp.sample_linear_quat's (quat.slerp with
 *   shortest=True): slerp_stored between the raw keys along the shorter arc (a dot of
 *   exactly 0 does not flip), the keys themselves at u = 0 and 1.
 * ok is False (nothing written) when the n >= 2 times are not strictly increasing and
 * finite. */
static PyObject *py_sample_linear(PyObject *self, PyObject *args) {
    PyObject *objs[4];
    int rotation;
    if (!PyArg_ParseTuple(args, "pOOOO", &rotation, &objs[0], &objs[1], &objs[2], &objs[3]))
        return NULL;
    Buffers B;
    if (take(&B, 4, objs, "---w") < 0) return NULL;
    const Py_ssize_t n = NDOUBLES(B.view[0]), m = NDOUBLES(B.view[2]);
    const Py_ssize_t width = n > 0 ? NDOUBLES(B.view[1]) / n : 0;
    if (n < 2 || width < 1 || (rotation && width != 4) || NDOUBLES(B.view[1]) != width * n ||
        NDOUBLES(B.view[3]) != width * m)
        return fail(&B, "sample_linear: inconsistent sizes");
    const double *s = B.view[0].buf, *p = B.view[1].buf, *t = B.view[2].buf;
    double *out = B.view[3].buf;
    const int ok = increasing(s, n);
    if (ok) {
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t j = 0; j < m; j++) {
            double u;
            const Py_ssize_t i = segment_at(s, n, t[j], &u);
            if (!rotation) {
                const double *a = p + width * i, *b = a + width;
                double *o = out + width * j;
                for (Py_ssize_t c = 0; c < width; c++) o[c] = (1.0 - u) * a[c] + u * b[c];
                continue;
            }
            Quat a = load_q(p + 4 * i), b = load_q(p + 4 * i + 4);
            if (qdot(a, b) < 0) {
                b.x = -b.x;
                b.y = -b.y;
                b.z = -b.z;
                b.w = -b.w;
            }
            Quat q = slerp_stored(a, b, u);
            double *o = out + 4 * j;
            o[0] = q.x;
            o[1] = q.y;
            o[2] = q.z;
            o[3] = q.w;
        }
        Py_END_ALLOW_THREADS
    }
    release(&B);
    return PyBool_FromLong(ok);
}

/* world_pose(parents, translation, rotation, scale, position, matrix) -> ok: forward
 * kinematics of J joints at m times (kinematics.world_transforms). parents (J,) as float64
 * (-1 for a root; every parent before its child), translation (J, m, 3), rotation (J, m, 4)
 * x y z w, scale (J, m, 3); into position (J, m, 3) and matrix (J, m, 3, 3), the world
 * linear map R S of the whole chain. Each local rotation matrix is
 * convert.matrix_from_quat's (normalized by dividing its products by |q|^2, unless within
 * 1e-15 of 1); ok is False for a zero or non-finite quaternion (nothing is then certain of
 * the outputs). */
static PyObject *py_world_pose(PyObject *self, PyObject *args) {
    PyObject *objs[6];
    if (!PyArg_ParseTuple(args, "OOOOOO", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4],
                          &objs[5]))
        return NULL;
    Buffers B;
    if (take(&B, 6, objs, "----ww") < 0) return NULL;
    const Py_ssize_t count = NDOUBLES(B.view[0]);
    const Py_ssize_t m = count > 0 ? NDOUBLES(B.view[1]) / (3 * count) : 0;
    if (NDOUBLES(B.view[1]) != 3 * count * m || NDOUBLES(B.view[2]) != 4 * count * m ||
        NDOUBLES(B.view[3]) != 3 * count * m || NDOUBLES(B.view[4]) != 3 * count * m ||
        NDOUBLES(B.view[5]) != 9 * count * m)
        return fail(&B, "world_pose: inconsistent sizes");
    const double *parents = B.view[0].buf, *tr = B.view[1].buf, *rot = B.view[2].buf;
    const double *sc = B.view[3].buf;
    double *pos = B.view[4].buf, *mat = B.view[5].buf;
    for (Py_ssize_t i = 0; i < count; i++) {
        double pj = parents[i];
        if (!(pj == -1.0 || (pj >= 0.0 && pj < (double)i && pj == floor(pj))))
            return fail(&B, "world_pose: a parent must be -1 or an earlier joint");
    }
    int ok = 1;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < count; i++) {
        const Py_ssize_t p = (Py_ssize_t)parents[i];
        for (Py_ssize_t k = 0; k < m; k++) {
            const Py_ssize_t at = i * m + k;
            const double *q = rot + 4 * at, *t = tr + 3 * at, *z = sc + 3 * at;
            const double x = q[0], y = q[1], zq = q[2], w = q[3];
            const double n2 = x * x + y * y + zq * zq + w * w;
            if (!(n2 > 0.0) || !isfinite(n2)) ok = 0;
            const double f = fabs(n2 - 1.0) <= 1e-15 ? 2.0 : 2.0 / n2;
            double R[9] = {
                1.0 - f * (y * y + zq * zq), f * (x * y - w * zq), f * (x * zq + w * y),
                f * (x * y + w * zq), 1.0 - f * (x * x + zq * zq), f * (y * zq - w * x),
                f * (x * zq - w * y), f * (y * zq + w * x), 1.0 - f * (x * x + y * y),
            };
            for (int r = 0; r < 3; r++)
                for (int c = 0; c < 3; c++) R[3 * r + c] *= z[c]; /* R diag(s) */
            double *P = pos + 3 * at, *M = mat + 9 * at;
            if (p < 0) {
                P[0] = t[0];
                P[1] = t[1];
                P[2] = t[2];
                memcpy(M, R, sizeof R);
            } else {
                const double *PP = pos + 3 * (p * m + k), *MP = mat + 9 * (p * m + k);
                for (int r = 0; r < 3; r++) {
                    P[r] = PP[r] + (MP[3 * r] * t[0] + MP[3 * r + 1] * t[1] + MP[3 * r + 2] * t[2]);
                    for (int c = 0; c < 3; c++)
                        M[3 * r + c] = MP[3 * r] * R[c] + MP[3 * r + 1] * R[3 + c] +
                                       MP[3 * r + 2] * R[6 + c];
                }
            }
        }
    }
    Py_END_ALLOW_THREADS
    release(&B);
    return PyBool_FromLong(ok);
}

/* The largest singular value of the row-major 3x3 matrix M (see py_sigma_max). */
static inline double sigma_max3(const double *M) {
    /* (row-major: column c is M[c], M[3 + c], M[6 + c]) */
    const double c00 = M[0], c01 = M[3], c02 = M[6];
    const double c10 = M[1], c11 = M[4], c12 = M[7];
    const double c20 = M[2], c21 = M[5], c22 = M[8];
    const double a = c00 * c00 + c01 * c01 + c02 * c02;
    const double b = c10 * c10 + c11 * c11 + c12 * c12;
    const double c = c20 * c20 + c21 * c21 + c22 * c22;
    const double d = c00 * c10 + c01 * c11 + c02 * c12;
    const double e = c00 * c20 + c01 * c21 + c02 * c22;
    const double f = c10 * c20 + c11 * c21 + c12 * c22;
    const double q = (a + b + c) / 3.0;
    const double p1 = d * d + e * e + f * f;
    const double p2 = (a - q) * (a - q) + (b - q) * (b - q) + (c - q) * (c - q) + 2.0 * p1;
    const double p = sqrt(p2 / 6.0);
    double largest = q;
    if (p > 0) {
        const double inv = 1.0 / p;
        const double ba = (a - q) * inv, bb = (b - q) * inv, bc = (c - q) * inv;
        const double bd = d * inv, be = e * inv, bf = f * inv;
        const double det =
            ba * (bb * bc - bf * bf) - bd * (bd * bc - bf * be) + be * (bd * bf - bb * be);
        double half = det / 2.0;
        half = half < -1.0 ? -1.0 : (half > 1.0 ? 1.0 : half);
        largest = q + 2.0 * p * cos(acos(half) / 3.0);
    }
    if (!(largest >= 0.0)) largest = largest < 0.0 ? 0.0 : largest; /* (NaN stays NaN) */
    const double trace = a + b + c;
    if (largest > trace) largest = trace;
    return sqrt(largest) * (1.0 + 1e-7);
}

/* sigma_max(m, out): the largest singular value of each 3x3 matrix of m (N, 3, 3) into out
 * (N,), posed.sigma_max's closed form (see there): the largest eigenvalue of m^T m by the
 * trigonometric formula for symmetric 3x3 matrices, capped by the trace, its square root
 * times (1 + 1e-7). */
static PyObject *py_sigma_max(PyObject *self, PyObject *args) {
    PyObject *objs[2];
    if (!PyArg_ParseTuple(args, "OO", &objs[0], &objs[1])) return NULL;
    Buffers B;
    if (take(&B, 2, objs, "-w") < 0) return NULL;
    const Py_ssize_t n = NDOUBLES(B.view[1]);
    if (NDOUBLES(B.view[0]) != 9 * n) return fail(&B, "sigma_max: inconsistent sizes");
    const double *mm = B.view[0].buf;
    double *out = B.view[1].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) out[i] = sigma_max3(mm + 9 * i);
    Py_END_ALLOW_THREADS
    release(&B);
    Py_RETURN_NONE;
}

/* -- the posed model's piece bounds (quatanim.posed) ---------------------------------- */
/* NaN-propagating max and min (as numpy's maximum and minimum). */
static inline double maxn(double a, double b) { return (a > b || isnan(a)) ? a : b; }
static inline double minn(double a, double b) { return (a < b || isnan(a)) ? a : b; }

/* quat.angle_between: the rotation angle between p and q (any length), 4 atan2(|p - s q|,
 * |p + s q|) after normalizing both, s the sign of their dot (+1 for 0). */
static inline double angle_any(const double *p, const double *q) {
    const double np2 = ((p[0] * p[0] + p[1] * p[1]) + p[2] * p[2]) + p[3] * p[3];
    const double nq2 = ((q[0] * q[0] + q[1] * q[1]) + q[2] * q[2]) + q[3] * q[3];
    const double dot = ((p[0] * q[0] + p[1] * q[1]) + p[2] * q[2]) + p[3] * q[3];
    const double rp = 1.0 / sqrt(np2);
    const double rq = (dot < 0 ? -1.0 : 1.0) / sqrt(nq2);
    double diff = 0.0, sum = 0.0;
    for (int i = 0; i < 4; i++) {
        const double a = p[i] * rp, b = q[i] * rq;
        diff += (a - b) * (a - b);
        sum += (a + b) * (a + b);
    }
    return 4.0 * atan2(sqrt(diff), sqrt(sum));
}

/* The rotation vector of qb qa^-1 along the shorter arc (posed's h times a piece's spatial
 * angular velocity). */
static inline void rotvec_between(const double *qb, const double *qa, double *out) {
    Quat r = qmul(load_q(qb), qconj(load_q(qa)));
    if (r.w < 0) {
        r.x = -r.x;
        r.y = -r.y;
        r.z = -r.z;
        r.w = -r.w;
    }
    const double sin_half = sqrt(r.x * r.x + r.y * r.y + r.z * r.z);
    const double angle = 2.0 * atan2(sin_half, r.w);
    const double factor = sin_half > 1e-12 ? angle / sin_half : 2.0;
    out[0] = r.x * factor;
    out[1] = r.y * factor;
    out[2] = r.z * factor;
}

static inline double norm3(const double *a) { return sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]); }

static inline double dist3(const double *a, const double *b) {
    const double x = a[0] - b[0], y = a[1] - b[1], z = a[2] - b[2];
    return sqrt(x * x + y * y + z * z);
}

/* max |component| of a - b (b NULL: of a). */
static inline double maxabs3(const double *a, const double *b) {
    double m = 0.0;
    for (int i = 0; i < 3; i++) m = maxn(m, fabs(b ? a[i] - b[i] : a[i]));
    return m;
}

/* The displacement bound of one body at one time: |ΔP| + σ_max(ΔA) radius for its ball
 * about the origin, or with clusters (balls (cx, cy, cz, ρ) in the joint's frame holding
 * its points) the largest |ΔP + ΔA c| + σ_max(ΔA) ρ. */
static inline double body_displacement(const double *dp, const double *dm, double sigma,
                                       double radius, const double *clusters, Py_ssize_t n) {
    if (n <= 0) return norm3(dp) + sigma * radius;
    double d = 0.0;
    for (Py_ssize_t c = 0; c < n; c++) {
        const double *u = clusters + 4 * c;
        double v[3];
        for (int r = 0; r < 3; r++)
            v[r] = dp[r] + ((dm[3 * r] * u[0] + dm[3 * r + 1] * u[1]) + dm[3 * r + 2] * u[2]);
        d = maxn(d, norm3(v) + sigma * u[3]);
    }
    return d;
}

/* piece_bounds(parents, radius, h, margin, ends, bound, start[, offsets, clusters]): the
 * posed certificate's bound on every joint's displacement over each piece (posed's
 * docstring, steps 3 and 4) and the displacement at each piece's start. parents (J,) as
 * float64 (-1: a root; parents first), radius (J,), h (k,) the pieces' lengths, margin the
 * relative margin (1 + margin on every bound); ends, a sequence of 20 arrays: for the
 * source at the pieces' starts (a), the output at a, the source at their ends (b) and the
 * output at b, in that order, local rotation (J, k, 4), translation (J, k, 3), scale (J,
 * k, 3), world position (J, k, 3) and world linear map (J, k, 3, 3). Optionally, joint j's
 * clusters are rows offsets[j] .. offsets[j + 1] of clusters (C, 4): (centre, radius) in
 * its frame, each within radius[j] of its origin (none: the ball about the origin). Out:
 * bound (J, k), start (J, k). */
static PyObject *py_piece_bounds(PyObject *self, PyObject *args) {
    enum { N_ALL = 27 };
    PyObject *objs[N_ALL], *ends;
    double margin;
    objs[25] = objs[26] = NULL;
    if (!PyArg_ParseTuple(args, "OOOdOOO|OO", &objs[0], &objs[1], &objs[2], &margin, &ends,
                          &objs[23], &objs[24], &objs[25], &objs[26]))
        return NULL;
    const int has_clusters = objs[25] != NULL && objs[26] != NULL;
    const int n_taken = has_clusters ? N_ALL : N_ALL - 2;
    PyObject *seq = PySequence_Fast(ends, "piece_bounds: the ends must be a sequence");
    if (!seq) return NULL;
    if (PySequence_Fast_GET_SIZE(seq) != 20) {
        Py_DECREF(seq);
        PyErr_SetString(PyExc_ValueError, "piece_bounds: expected 20 arrays (4 ends x 5)");
        return NULL;
    }
    for (int i = 0; i < 20; i++) objs[3 + i] = PySequence_Fast_GET_ITEM(seq, i);
    Buffers B;
    char writable[N_ALL + 1];
    memset(writable, '-', N_ALL);
    writable[23] = writable[24] = 'w';
    writable[N_ALL] = 0;
    int taken = take(&B, n_taken, objs, writable);
    Py_DECREF(seq); /* (the views keep their arrays alive) */
    if (taken < 0) return NULL;
    const Py_ssize_t count = NDOUBLES(B.view[0]), k = NDOUBLES(B.view[2]);
    static const int width[5] = {4, 3, 3, 3, 9};
    int bad = NDOUBLES(B.view[1]) != count || NDOUBLES(B.view[23]) != count * k ||
              NDOUBLES(B.view[24]) != count * k;
    for (int i = 0; i < 20; i++) bad |= NDOUBLES(B.view[3 + i]) != width[i % 5] * count * k;
    const double *offsets = NULL, *clusters = NULL;
    if (has_clusters) {
        bad |= NDOUBLES(B.view[25]) != count + 1 || NDOUBLES(B.view[26]) % 4 != 0;
        offsets = B.view[25].buf;
        clusters = B.view[26].buf;
    }
    if (bad) return fail(&B, "piece_bounds: inconsistent sizes");
    const double *parents = B.view[0].buf, *radius = B.view[1].buf, *h = B.view[2].buf;
    for (Py_ssize_t i = 0; i < count; i++) {
        double pj = parents[i];
        if (!(pj == -1.0 || (pj >= 0.0 && pj < (double)i && pj == floor(pj))))
            return fail(&B, "piece_bounds: a parent must be -1 or an earlier joint");
    }
    if (has_clusters) {
        const double rows = (double)(NDOUBLES(B.view[26]) / 4);
        for (Py_ssize_t i = 0; i <= count; i++) {
            const double o = offsets[i];
            if (!(o >= 0.0 && o <= rows && o == floor(o) && (i == 0 || o >= offsets[i - 1])))
                return fail(&B, "piece_bounds: offsets must be increasing row indices");
        }
    }
    /* [clip-end][field]: 0 source at a, 1 output at a, 2 source at b, 3 output at b. */
    const double *in[4][5];
    for (int c = 0; c < 4; c++)
        for (int f = 0; f < 5; f++) in[c][f] = B.view[3 + 5 * c + f].buf;
    double *bound = B.view[23].buf, *start = B.view[24].buf;
    double *scratch = malloc((size_t)(count > 0 ? count : 1) * 11 * sizeof(double));
    if (!scratch) {
        release(&B);
        return PyErr_NoMemory();
    }
    const double up = 1.0 + margin;
    Py_BEGIN_ALLOW_THREADS
    /* Per joint, parents first: ‖A_j‖ and ‖Ȧ_j‖ of the source, ‖ΔȦ_j‖, |ΔṖ_j| and the sup
     * of ‖ΔA_j‖ over the piece; for the second-order bounds, ‖A_j‖ and ‖Ȧ_j‖ of the
     * output and ‖Ä_j‖, |P̈_j| of both. */
    double *norm_a = scratch, *adot = scratch + count, *dadot = scratch + 2 * count;
    double *dpdot = scratch + 3 * count, *da_sup = scratch + 4 * count;
    double *norm_a_out = scratch + 5 * count, *adot_out = scratch + 6 * count;
    double *addot = scratch + 7 * count, *addot_out = scratch + 8 * count;
    double *pddot = scratch + 9 * count, *pddot_out = scratch + 10 * count;
    for (Py_ssize_t i = 0; i < k; i++) {
        const double hi = h[i], inv_h = hi > 0 ? 1.0 / hi : 0.0;
        for (Py_ssize_t j = 0; j < count; j++) {
            const Py_ssize_t at = j * k + i;
            const double *sa_r = in[0][0] + 4 * at, *oa_r = in[1][0] + 4 * at;
            const double *sb_r = in[2][0] + 4 * at, *ob_r = in[3][0] + 4 * at;
            const double *sa_t = in[0][1] + 3 * at, *oa_t = in[1][1] + 3 * at;
            const double *sb_t = in[2][1] + 3 * at, *ob_t = in[3][1] + 3 * at;
            const double *sa_s = in[0][2] + 3 * at, *oa_s = in[1][2] + 3 * at;
            const double *sb_s = in[2][2] + 3 * at, *ob_s = in[3][2] + 3 * at;
            /* Displacements at both ends: |ΔP| + σ_max(ΔA) radius (or by clusters). */
            double dm_a[9], dm_b[9], dp_a[3], dp_b[3];
            for (int e = 0; e < 9; e++) {
                dm_a[e] = in[1][4][9 * at + e] - in[0][4][9 * at + e];
                dm_b[e] = in[3][4][9 * at + e] - in[2][4][9 * at + e];
            }
            for (int e = 0; e < 3; e++) {
                dp_a[e] = in[1][3][3 * at + e] - in[0][3][3 * at + e];
                dp_b[e] = in[3][3][3 * at + e] - in[2][3][3 * at + e];
            }
            const double da_a = sigma_max3(dm_a), da_b = sigma_max3(dm_b);
            const Py_ssize_t c0 = has_clusters ? (Py_ssize_t)offsets[j] : 0;
            const Py_ssize_t nc = has_clusters ? (Py_ssize_t)offsets[j + 1] - c0 : 0;
            const double *cl = has_clusters ? clusters + 4 * c0 : NULL;
            const double d_a = body_displacement(dp_a, dm_a, da_a, radius[j], cl, nc) * up;
            const double d_b = body_displacement(dp_b, dm_b, da_b, radius[j], cl, nc) * up;
            /* Local angular speeds and the local rotation error's sup (Lipschitz |Δw|). */
            const double w_src = angle_any(sa_r, sb_r) * inv_h;
            const double w_out = angle_any(oa_r, ob_r) * inv_h;
            double vo[3], vs[3];
            rotvec_between(ob_r, oa_r, vo);
            rotvec_between(sb_r, sa_r, vs);
            const double dv[3] = {vo[0] - vs[0], vo[1] - vs[1], vo[2] - vs[2]};
            const double dw = norm3(dv) * inv_h;
            const double ea = angle_any(sa_r, oa_r), eb = angle_any(sb_r, ob_r);
            const double e_sup = minn(0.5 * (ea + eb + dw * hi), M_PI);
            const double chord = 2.0 * sin(0.5 * e_sup);
            /* Scales (diagonal: operator norm = largest |component|) and their rates. */
            const double s_src = maxn(maxabs3(sa_s, NULL), maxabs3(sb_s, NULL));
            const double s_out = maxn(maxabs3(oa_s, NULL), maxabs3(ob_s, NULL));
            const double ds = maxn(maxabs3(oa_s, sa_s), maxabs3(ob_s, sb_s));
            const double sdot_src = maxabs3(sb_s, sa_s) * inv_h;
            const double sdot_out = maxabs3(ob_s, oa_s) * inv_h;
            double dd[3];
            for (int c = 0; c < 3; c++) dd[c] = (ob_s[c] - oa_s[c]) - (sb_s[c] - sa_s[c]);
            const double dsdot = maxabs3(dd, NULL) * inv_h;
            /* Translations: linear on the piece, so sups are at the ends. */
            const double tau_src = maxn(norm3(sa_t), norm3(sb_t));
            const double taudot_src = dist3(sb_t, sa_t) * inv_h;
            const double tau_out = maxn(norm3(oa_t), norm3(ob_t));
            const double dtau = maxn(dist3(oa_t, sa_t), dist3(ob_t, sb_t));
            const double taudot_out = dist3(ob_t, oa_t) * inv_h;
            for (int c = 0; c < 3; c++) dd[c] = (ob_t[c] - oa_t[c]) - (sb_t[c] - sa_t[c]);
            const double dtaudot = norm3(dd) * inv_h;
            /* Local linear maps L = R S. */
            const double l_src = s_src, l_out = s_out;
            const double dl = chord * s_out + ds;
            const double ldot_src = w_src * s_src + sdot_src;
            const double ldot_out = w_out * s_out + sdot_out;
            const double dldot =
                (dw + chord * w_src) * s_out + w_src * ds + chord * sdot_out + dsdot;
            /* ‖L̈‖: R slerps at a constant angular velocity (‖R̈‖ = w²) and S is linear. */
            const double lddot_src = w_src * w_src * s_src + 2.0 * w_src * sdot_src;
            const double lddot_out = w_out * w_out * s_out + 2.0 * w_out * sdot_out;
            /* World quantities from the parent's. */
            double pa = 1.0, padot = 0.0, pdadot = 0.0, pdpdot = 0.0, pda = 0.0;
            double pa_out = 1.0, padot_out = 0.0, paddot = 0.0, paddot_out = 0.0;
            double ppddot = 0.0, ppddot_out = 0.0;
            const Py_ssize_t p = (Py_ssize_t)parents[j];
            if (p >= 0) {
                pa = norm_a[p];
                padot = adot[p];
                pdadot = dadot[p];
                pdpdot = dpdot[p];
                pda = da_sup[p];
                pa_out = norm_a_out[p];
                padot_out = adot_out[p];
                paddot = addot[p];
                paddot_out = addot_out[p];
                ppddot = pddot[p];
                ppddot_out = pddot_out[p];
            }
            norm_a[j] = pa * l_src;
            adot[j] = padot * l_src + pa * ldot_src;
            norm_a_out[j] = pa_out * l_out;
            adot_out[j] = padot_out * l_out + pa_out * ldot_out;
            /* A = A_p L: Ä = Ä_p L + 2 Ȧ_p L̇ + A_p L̈; P = P_p + A_p τ (τ linear):
             * P̈ = P̈_p + Ä_p τ + 2 Ȧ_p τ̇. */
            addot[j] = paddot * l_src + 2.0 * padot * ldot_src + pa * lddot_src;
            addot_out[j] = paddot_out * l_out + 2.0 * padot_out * ldot_out + pa_out * lddot_out;
            pddot[j] = ppddot + paddot * tau_src + 2.0 * padot * taudot_src;
            pddot_out[j] = ppddot_out + paddot_out * tau_out + 2.0 * padot_out * taudot_out;
            dadot[j] = pdadot * l_out + padot * dl + pda * ldot_out + pa * dldot;
            dpdot[j] = pdpdot + pdadot * tau_out + padot * dtau + pda * taudot_out + pa * dtaudot;
            if (hi > 0) {
                /* The same rates from the ends: for f smooth on [a, b], sup |f'| <=
                 * |f(b) - f(a)| / h + (h / 2) sup |f''|. The recursion above bounds each
                 * local difference on its own, so where a joint's keys undo its parent's
                 * error (quatanim.compensate) it adds what cancels; this one sees the
                 * world difference itself. Either is a bound: the smaller is kept. */
                double ddm[9], ddp[3];
                for (int e = 0; e < 9; e++) ddm[e] = dm_b[e] - dm_a[e];
                for (int e = 0; e < 3; e++) ddp[e] = dp_b[e] - dp_a[e];
                const double half = 0.5 * hi;
                dadot[j] = minn(dadot[j], sigma_max3(ddm) * inv_h + half * (addot[j] + addot_out[j]));
                dpdot[j] = minn(dpdot[j], norm3(ddp) * inv_h + half * (pddot[j] + pddot_out[j]));
            }
            da_sup[j] = 0.5 * (da_a + da_b + dadot[j] * hi);
            const double rate = (dpdot[j] + dadot[j] * radius[j]) * up;
            bound[at] = 0.5 * (d_a + d_b + rate * hi);
            start[at] = d_a;
        }
    }
    Py_END_ALLOW_THREADS
    free(scratch);
    release(&B);
    Py_RETURN_NONE;
}

/* rows_finite_min_norm2(values, width) -> (finite, min): whether every value is finite and
 * the smallest squared norm of its rows of `width` (+inf for none): one pass, for the key
 * checks' fast path (checks._rows_finite_min_norm2). A finite sum proves every value of
 * its row finite (an infinity or a NaN stays in it); one that overflows is reported as not
 * finite, and the caller then looks closer. */
static PyObject *py_rows_finite_min_norm2(PyObject *self, PyObject *args) {
    PyObject *objs[1];
    Py_ssize_t width;
    if (!PyArg_ParseTuple(args, "On", &objs[0], &width)) return NULL;
    Buffers B;
    if (take(&B, 1, objs, "-") < 0) return NULL;
    Py_ssize_t count = NDOUBLES(B.view[0]);
    if (width < 1 || count % width != 0)
        return fail(&B, "rows_finite_min_norm2: size not a multiple of the width");
    const double *v = B.view[0].buf;
    int finite = 1;
    double lowest = INFINITY;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < count; i += width) {
        double n2 = 0.0, sum = 0.0;
        for (Py_ssize_t c = 0; c < width; c++) {
            n2 += v[i + c] * v[i + c];
            sum += v[i + c];
        }
        if (!isfinite(sum)) finite = 0;
        if (n2 < lowest) lowest = n2;
    }
    Py_END_ALLOW_THREADS
    release(&B);
    return Py_BuildValue("Od", finite ? Py_True : Py_False, lowest);
}

/* prepare_rotation(values, out) -> (flips, max |norm - 1|, ok): normalized, sign-continuous
 * keys into out (both (n, 4)); ok is False when a key is zero-length or not finite (the
 * caller then reports it with its own message). Flips follow quat.fix_signs: a key is negated
 * when its dot with the previous fixed key is < 0 (a dot of exactly 0 never flips). */
static PyObject *py_prepare_rotation(PyObject *self, PyObject *args) {
    PyObject *objs[2];
    if (!PyArg_ParseTuple(args, "OO", &objs[0], &objs[1])) return NULL;
    Buffers B;
    if (take(&B, 2, objs, "-w") < 0) return NULL;
    if (NDOUBLES(B.view[0]) != NDOUBLES(B.view[1]) || NDOUBLES(B.view[0]) % 4 != 0)
        return fail(&B, "prepare_rotation: inconsistent sizes");
    Py_ssize_t n = NDOUBLES(B.view[0]) / 4, flips = 0;
    const double *in = B.view[0].buf;
    double *out = B.view[1].buf;
    double dev = 0.0;
    int ok = 1;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *q = in + 4 * i;
        double nrm = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        if (!(nrm >= 1e-12) || !isfinite(nrm)) {
            ok = 0;
            break;
        }
        double d = fabs(nrm - 1.0);
        if (d > dev) dev = d;
        double *r = out + 4 * i;
        for (int c = 0; c < 4; c++) r[c] = q[c] / nrm;
        if (i > 0) {
            const double *prev = r - 4;
            /* The rule of quat.hemisphere_signs, applied to the already fixed previous key. */
            double dot = prev[0] * r[0] + prev[1] * r[1] + prev[2] * r[2] + prev[3] * r[3];
            if (dot < 0) {
                for (int c = 0; c < 4; c++) r[c] = -r[c];
                flips++;
            }
        }
    }
    Py_END_ALLOW_THREADS
    release(&B);
    return Py_BuildValue("ndO", flips, dev, ok ? Py_True : Py_False);
}

/* A codec argument: None (float32 keys anywhere) or (vcodec, vbits, vstep, tstep) with
 * vstep None or a buffer of `width` float64 steps (VALUE_EXP: powers of two). Fills C's codec
 * fields; `step` holds the vstep view (released by release_codec). Returns -1 with an
 * exception set. `end`: the source's last time (a lattice must stay float32-exact). */
typedef struct {
    Py_buffer view;
    int held;
} CodecArg;

static void release_codec(CodecArg *A) {
    if (A->held) PyBuffer_Release(&A->view);
    A->held = 0;
}

static int parse_codec(PyObject *codec, int kind, Py_ssize_t width, const Source *S,
                       Config *C, CodecArg *A, const char *who) {
    A->held = 0;
    C->vcodec = VALUE_FLOAT32;
    C->vbits = 0;
    C->vstep = NULL;
    C->tstep = 0.0;
    C->tsnap = 0.0;
    if (codec == NULL || codec == Py_None) return 0;
    PyObject *step_obj;
    if (!PyArg_ParseTuple(codec, "iiOdd", &C->vcodec, &C->vbits, &step_obj, &C->tstep,
                          &C->tsnap))
        return -1;
    if (!(C->tsnap >= 0.0 && C->tsnap < 1.0)) {
        PyErr_Format(PyExc_ValueError, "%s: the time snap share must be in [0, 1)", who);
        return -1;
    }
    int v = C->vcodec, ok;
    if (kind == ROTATION)
        ok = v == VALUE_FLOAT32 || v == VALUE_SNORM16 || v == VALUE_SNORM8 || v == VALUE_QUAT;
    else
        ok = v == VALUE_FLOAT32 || v == VALUE_EXP || v == VALUE_SNORM16 || v == VALUE_SNORM8 ||
             v == VALUE_UNORM16 || v == VALUE_UNORM8;
    if (!ok) {
        PyErr_Format(PyExc_ValueError, "%s: value codec %d does not apply", who, v);
        return -1;
    }
    if (v == VALUE_QUAT && (C->vbits < 4 || C->vbits > 16)) {
        PyErr_Format(PyExc_ValueError, "%s: QUATERNION filter bits must be 4 to 16", who);
        return -1;
    }
    if (v == VALUE_EXP) {
        if (PyObject_GetBuffer(step_obj, &A->view, PyBUF_C_CONTIGUOUS) < 0) return -1;
        A->held = 1;
        const double *st = A->view.buf;
        ok = NDOUBLES(A->view) == width;
        for (Py_ssize_t c = 0; ok && c < width; c++) {
            int e;
            ok = st[c] > 0 && isfinite(st[c]) && frexp(st[c], &e) == 0.5 && e - 1 >= -100 &&
                 e - 1 <= 100;
        }
        if (!ok) {
            release_codec(A);
            PyErr_Format(PyExc_ValueError,
                         "%s: EXPONENTIAL steps must be %zd powers of two 2^-100..2^100", who,
                         width);
            return -1;
        }
        C->vstep = st;
    }
    if (C->tstep != 0.0) {
        int e;
        double end = S->s[S->n - 1];
        if (!(C->tstep > 0) || frexp(C->tstep, &e) != 0.5 || !(end / C->tstep < 16777216.0)) {
            release_codec(A);
            PyErr_Format(PyExc_ValueError,
                         "%s: the time lattice must be a power of two, fine enough that every "
                         "point up to the last time is float32-exact",
                         who);
            return -1;
        }
    }
    return 0;
}

/* greedy(kind, s, p, w, width, tol, nlerp, max_step, bisect_steps, fit, mode, nlerp_table
 *        [, lookahead[, codec[, linear]]]) -> (times bytes, keys bytes, worst, where,
 *        rounding); keys are the codec's codes (float32 values without a codec); linear
 *        (default true): linearized trials where they apply (see linear_trial). */
static PyObject *py_greedy(PyObject *self, PyObject *args) {
    int kind, nlerp, bisect_steps, fit, mode, lookahead = 0, linear = 1;
    Py_ssize_t width;
    double tol, max_step;
    PyObject *objs[4]; /* s, p, w, nlerp_table */
    PyObject *codec = NULL;
    if (!PyArg_ParseTuple(args, "iOOOndpdipiO|pOp", &kind, &objs[0], &objs[1], &objs[2],
                          &width, &tol, &nlerp, &max_step, &bisect_steps, &fit, &mode, &objs[3],
                          &lookahead, &codec, &linear))
        return NULL;
    Buffers B;
    Source S;
    if (source_args(&B, 4, objs, kind, width, "greedy", &S) < 0) return NULL;
    Config C = {kind,         nlerp,    mode,           fit,  FIT_SHIFT, lookahead && fit,
                bisect_steps, max_step, B.view[3].buf, NULL};
    CodecArg A;
    if (parse_codec(codec, kind, width, &S, &C, &A, "greedy") < 0) return fail(&B, NULL);
    /* Linearized trials for float32 keys played by slerp (where storage and players are
     * what linear_trial models), steps long enough that the limit never binds there. */
    C.linear = linear && kind == ROTATION && !nlerp && C.vcodec == VALUE_FLOAT32 &&
               C.tstep == 0.0 && C.tsnap == 0.0 && !C.lookahead &&
               max_step >= 4.0 * THETA_LINEAR;
    if ((nlerp || C.vcodec != VALUE_FLOAT32) && NDOUBLES(B.view[3]) != 181) {
        release_codec(&A);
        return fail(&B, "greedy: nlerp_table needs 181 entries");
    }
    double *scratch = malloc(4 * (size_t)width * sizeof(double));
    if (!scratch) {
        release_codec(&A);
        PyErr_NoMemory();
        return fail(&B, NULL);
    }
    C.scratch = scratch;
    double rounding = 0.0;
    C.rounding = &rounding;
    Work W;
    memset(&W, 0, sizeof W);
    W.cur = &W.trial[0];
    W.kept = &W.trial[1];
    W.cos_half_step = cos(0.5 * max_step);
    W.cos_half_limit = cos(0.5 * max_step - STEP_MARGIN);
    W.lin_reach2 = linear_reach(tol) * linear_reach(tol);
    C.work = &W;
    Placement pl;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = greedy(&S, &C, tol, &pl);
    Py_END_ALLOW_THREADS
    free(W.trial[0].p);
    free(W.trial[1].p);
    free(scratch);
    release_codec(&A);
    release(&B);
    if (rc < 0) return PyErr_NoMemory();
    return placement_result(&pl, width);
}

/* certify_output(kind, s, p, w, width, times, values, nlerp, slack, mode, nlerp_table
 *                [, codec]) -> (worst, where): certified max error of a whole output track
 *   (keys as stored: the codec's codes, or float32 values without a codec). */
static PyObject *py_certify_output(PyObject *self, PyObject *args) {
    int kind, nlerp, mode;
    Py_ssize_t width;
    double slack;
    PyObject *objs[6]; /* s, p, w, times, values, nlerp_table */
    PyObject *codec = NULL;
    if (!PyArg_ParseTuple(args, "iOOOnOOpdiO|O", &kind, &objs[0], &objs[1], &objs[2], &width,
                          &objs[3], &objs[4], &nlerp, &slack, &mode, &objs[5], &codec))
        return NULL;
    Buffers B;
    Source S;
    if (source_args(&B, 6, objs, kind, width, "certify_output", &S) < 0) return NULL;
    Config C = {kind, nlerp, mode, 0, 0.0, 0, 0, INFINITY, B.view[5].buf, NULL};
    CodecArg A;
    if (parse_codec(codec, kind, width, &S, &C, &A, "certify_output") < 0) return fail(&B, NULL);
    Py_ssize_t m = NDOUBLES(B.view[3]);
    if (m < 1 || NDOUBLES(B.view[4]) != m * width ||
        ((nlerp || C.vcodec != VALUE_FLOAT32) && NDOUBLES(B.view[5]) != 181)) {
        release_codec(&A);
        return fail(&B, "certify_output: output arrays of inconsistent sizes");
    }
    double *scratch = malloc(6 * (size_t)width * sizeof(double));
    if (!scratch) {
        release_codec(&A);
        PyErr_NoMemory();
        return fail(&B, NULL);
    }
    C.scratch = scratch;
    double *va = scratch + 4 * width, *vb = scratch + 5 * width;
    const double *times = B.view[3].buf, *vals = B.view[4].buf, *table = B.view[5].buf;
    double worst = 0.0, where = times[0];
    Py_BEGIN_ALLOW_THREADS
    if (m == 1 && kind == ROTATION) {
        double length;
        double spread;
        Quat k = key_quat_spread(&C, vals, &length, &spread);
        worst = certify_constant(&S, k, INFINITY, &where) + 2.0 * spread;
    } else if (m == 1) {
        where = S.s[0];
        key_vec(&C, vals, width, va);
        for (Py_ssize_t k = 0; k < S.n; k++) {
            double e = vec_err(S.p + width * k, va, width, mode);
            if (isnan(e)) e = INFINITY;
            if (e > worst) {
                worst = e;
                where = S.s[k];
            }
        }
    } else {
        Py_ssize_t ka = 0;
        for (Py_ssize_t i = 0; i + 1 < m; i++) {
            double at, e;
            ka = seg_of(&S, times[i], ka);
            if (kind == ROTATION) {
                double na, nb, sa, sb;
                Quat a = key_quat_spread(&C, vals + 4 * i, &na, &sa);
                Quat b = key_quat_spread(&C, vals + 4 * i + 4, &nb, &sb);
                /* A segment whose plain Lipschitz bounds stay under the largest error so far
                 * cannot change it (nor where it is): no need to refine them. */
                if (worst > 0.0 && certify_rotation_upper(&S, times[i], a, times[i + 1], b, na,
                                                          nb, sa + sb, ka, nlerp, table) < worst)
                    continue;
                e = certify_rotation(&S, times[i], a, times[i + 1], b, na, nb, sa + sb, ka,
                                     INFINITY, nlerp, INFINITY, slack, table, NULL, &at);
            } else {
                key_vec(&C, vals + width * i, width, va);
                key_vec(&C, vals + width * (i + 1), width, vb);
                e = certify_vector(&S, times[i], va, times[i + 1], vb, ka, mode, INFINITY,
                                   scratch, &at);
            }
            if (e > worst) {
                worst = e;
                where = at;
            }
        }
    }
    Py_END_ALLOW_THREADS
    free(scratch);
    release_codec(&A);
    release(&B);
    return Py_BuildValue("dd", worst, where);
}

/* The arguments of encode_keys and decode_keys (kind, width, keys buffer, codec), parsed and
 * checked: the keys' buffer taken, their count, and the codec's configuration (its source
 * a single zero key: a codec only needs the width). -1 with the exception set. */
typedef struct {
    int kind;
    Py_ssize_t width, n;
    Buffers B;
    Config C;
    CodecArg A;
} KeyArgs;

static int key_args(PyObject *args, const char *name, KeyArgs *K) {
    PyObject *objs[1], *codec;
    if (!PyArg_ParseTuple(args, "inOO", &K->kind, &K->width, &objs[0], &codec)) return -1;
    const int kind = K->kind;
    const Py_ssize_t width = K->width;
    if ((kind != ROTATION && kind != VECTOR) || width < 1 || (kind == ROTATION && width != 4)) {
        PyErr_Format(PyExc_ValueError, "%s: bad kind or width", name);
        return -1;
    }
    if (take(&K->B, 1, objs, "-") < 0) return -1;
    K->n = NDOUBLES(K->B.view[0]) / width;
    if (K->n * width != NDOUBLES(K->B.view[0])) {
        PyErr_Format(PyExc_ValueError, "%s: inconsistent sizes", name);
        release(&K->B);
        return -1;
    }
    static const double zero = 0.0;
    Source S = {&zero, NULL, NULL, 1, width};
    Config C = {kind, 0, 0, 0, 0.0, 0, 0, INFINITY, NULL, NULL};
    K->C = C;
    if (parse_codec(codec, kind, width, &S, &K->C, &K->A, name) < 0) {
        release(&K->B);
        return -1;
    }
    return 0;
}

/* encode_keys(kind, width, values, codec) -> codes bytes: each key (unit rotations, or
 * vectors) stored with the codec, as the greedy stores proposed keys (on the value given). */
static PyObject *py_encode_keys(PyObject *self, PyObject *args) {
    KeyArgs K;
    if (key_args(args, "encode_keys", &K) < 0) return NULL;
    const Py_ssize_t width = K.width, n = K.n;
    PyObject *out = PyByteArray_FromStringAndSize(NULL, n * width * (Py_ssize_t)sizeof(double));
    if (!out) {
        release_codec(&K.A);
        return fail(&K.B, NULL);
    }
    double *dst = (double *)PyByteArray_AS_STRING(out);
    const double *src = K.B.view[0].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        if (K.kind == ROTATION) {
            Quat q = load_q(src + 4 * i);
            encode_rot(&K.C, q, q, i > 0 ? dst + 4 * (i - 1) : NULL, dst + 4 * i);
        } else {
            encode_vec(&K.C, src + width * i, width, dst + width * i);
        }
    }
    Py_END_ALLOW_THREADS
    release_codec(&K.A);
    release(&K.B);
    return out;
}

/* decode_keys(kind, width, codes, codec) -> (values bytes, lengths bytes, spreads bytes):
 * what a player decodes from each stored key (rotations: as decoded, not normalized;
 * lengths = their lengths, spreads = how far decoders may place them apart, see
 * key_quat_spread; vectors: lengths 1, spreads 0). */
static PyObject *py_decode_keys(PyObject *self, PyObject *args) {
    KeyArgs K;
    if (key_args(args, "decode_keys", &K) < 0) return NULL;
    const Py_ssize_t width = K.width, n = K.n;
    PyObject *vals = PyByteArray_FromStringAndSize(NULL, n * width * (Py_ssize_t)sizeof(double));
    PyObject *lens = PyByteArray_FromStringAndSize(NULL, n * (Py_ssize_t)sizeof(double));
    PyObject *sprd = PyByteArray_FromStringAndSize(NULL, n * (Py_ssize_t)sizeof(double));
    if (!vals || !lens || !sprd) {
        Py_XDECREF(vals);
        Py_XDECREF(lens);
        Py_XDECREF(sprd);
        release_codec(&K.A);
        return fail(&K.B, NULL);
    }
    double *dv = (double *)PyByteArray_AS_STRING(vals), *dl = (double *)PyByteArray_AS_STRING(lens);
    double *ds = (double *)PyByteArray_AS_STRING(sprd);
    const double *src = K.B.view[0].buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        ds[i] = 0.0;
        if (K.kind == ROTATION) {
            double length;
            Quat q = key_quat_spread(&K.C, src + 4 * i, &length, ds + i);
            dv[4 * i] = q.x * length;
            dv[4 * i + 1] = q.y * length;
            dv[4 * i + 2] = q.z * length;
            dv[4 * i + 3] = q.w * length;
            dl[i] = length;
        } else {
            key_vec(&K.C, src + width * i, width, dv + width * i);
            dl[i] = 1.0;
        }
    }
    release_codec(&K.A);
    release(&K.B);
    return Py_BuildValue("NNN", vals, lens, sprd);
}

/* -- shared key frames ---------------------------------------------------------------------- */
/* Several channels keyed at one set of frames (one time accessor for all), whole frames
 * removed together where every channel still certifies without them (as ACL's keyframe
 * stripping): a greedy over the frames from the first, each step to the furthest frame from
 * which every channel's segment certifies within its own tolerance. Each channel's key at a
 * frame is its source value there, stored with its codec. */
typedef struct {
    Source S;
    Config C;
    Buffers B;
    CodecArg A;
    double tol;
    double *codes; /* (nf, width): the stored key at every frame */
    double worst, where;
    Py_ssize_t hint;
} Strand;

/* Whether segment frames a -> b certifies for every strand (each within its tolerance);
 * `first` is the strand to try first (the last one that failed). With `record`, every
 * strand's error is measured (no early stop) and its worst updated. */
static int strands_pass(Strand *st, Py_ssize_t count, const double *F, Py_ssize_t a,
                        Py_ssize_t b, Py_ssize_t *first, int record) {
    for (Py_ssize_t j = 0; j < count; j++) {
        Py_ssize_t i = (j + *first) % count;
        Strand *x = &st[i];
        Py_ssize_t wd = x->S.width;
        double where;
        x->hint = seg_of(&x->S, F[a], x->hint);
        /* (Within the tolerance, bounds are refined until under it: the recorded error is
         * then the one that certified.) */
        double e = check(&x->S, &x->C, F[a], x->codes + wd * a, F[b], x->codes + wd * b,
                         x->hint, x->tol, x->C.max_step, &where);
        if (record) {
            if (e > x->worst) {
                x->worst = e;
                x->where = where;
            }
        } else if (!(e <= x->tol)) {
            *first = i;
            return 0;
        }
    }
    return 1;
}

static void strip_frames(Strand *st, Py_ssize_t count, const double *F, Py_ssize_t nf,
                         char *kept) {
    for (Py_ssize_t i = 0; i < count; i++) {
        Strand *x = &st[i];
        Py_ssize_t wd = x->S.width, k = 0;
        for (Py_ssize_t f = 0; f < nf; f++) {
            k = seg_of(&x->S, F[f], k);
            if (x->C.kind == ROTATION) {
                Quat q = ref_at(&x->S, F[f], k);
                encode_rot(&x->C, q, q, f > 0 ? x->codes + 4 * (f - 1) : NULL,
                           x->codes + 4 * f);
            } else {
                double *v = x->C.scratch + 2 * wd;
                vec_ref(&x->S, F[f], k, v);
                encode_vec(&x->C, v, wd, x->codes + wd * f);
            }
        }
        x->worst = 0.0;
        x->where = F[0];
        x->hint = 0;
    }
    memset(kept, 0, (size_t)nf);
    kept[0] = 1;
    Py_ssize_t a = 0, span = 1, first = 0;
    while (a < nf - 1) {
        Py_ssize_t ok = -1, bad = nf, b = a + span < nf - 1 ? a + span : nf - 1, stepn = 1;
        for (;;) {
            if (strands_pass(st, count, F, a, b, &first, 0)) {
                ok = b;
                if (b == nf - 1 || bad < nf) break;
                b = b + stepn < nf - 1 ? b + stepn : nf - 1;
            } else {
                bad = b;
                if (ok >= 0 || b == a + 1) break;
                b = b - stepn > a + 1 ? b - stepn : a + 1;
            }
            stepn *= 2;
        }
        if (ok >= 0 && bad < nf) {
            while (bad - ok > 1) {
                Py_ssize_t mid = (ok + bad) / 2;
                if (strands_pass(st, count, F, a, mid, &first, 0))
                    ok = mid;
                else
                    bad = mid;
            }
        }
        if (ok < 0) ok = a + 1; /* nothing certifies: the next frame (its error is reported) */
        strands_pass(st, count, F, a, ok, &first, 1);
        kept[ok] = 1;
        span = ok - a;
        a = ok;
    }
}

/* strip(frames, channels) -> (kept bytes (one 0/1 per frame), [codes bytes], [worst],
 *   [where]); channels: a list of (kind, s, p, w, width, tol, nlerp, mode, max_step,
 *   nlerp_table, codec), each a source (as for greedy) spanning exactly the frames' range. */
static PyObject *py_strip(PyObject *self, PyObject *args) {
    PyObject *frames_obj, *list;
    if (!PyArg_ParseTuple(args, "OO!", &frames_obj, &PyList_Type, &list)) return NULL;
    Buffers FB;
    if (take(&FB, 1, &frames_obj, "-") < 0) return NULL;
    Py_ssize_t nf = NDOUBLES(FB.view[0]), count = PyList_GET_SIZE(list);
    const double *F = FB.view[0].buf;
    if (nf < 2 || count < 1) return fail(&FB, "strip: needs 2 frames and a channel");
    for (Py_ssize_t f = 1; f < nf; f++)
        if (!(F[f] > F[f - 1])) return fail(&FB, "strip: frames must increase");
    Strand *st = calloc((size_t)count, sizeof(Strand));
    if (!st) {
        PyErr_NoMemory();
        return fail(&FB, NULL);
    }
    Py_ssize_t made = 0;
    PyObject *result = NULL;
    for (; made < count; made++) {
        Strand *x = &st[made];
        PyObject *objs[4], *codec;
        int kind, nlerp, mode;
        Py_ssize_t width;
        double max_step;
        if (!PyArg_ParseTuple(PyList_GET_ITEM(list, made), "iOOOndpidOO", &kind, &objs[0],
                              &objs[1], &objs[2], &width, &x->tol, &nlerp, &mode, &max_step,
                              &objs[3], &codec))
            goto done;
        if (source_args(&x->B, 4, objs, kind, width, "strip", &x->S) < 0) goto done;
        if (x->S.s[0] != F[0] || x->S.s[x->S.n - 1] != F[nf - 1]) {
            release(&x->B);
            PyErr_SetString(PyExc_ValueError, "strip: a channel does not span the frames");
            goto done;
        }
        Config C = {kind, nlerp, mode, 0, 0.0, 0, 0, max_step, x->B.view[3].buf, NULL};
        x->C = C;
        if (parse_codec(codec, kind, width, &x->S, &x->C, &x->A, "strip") < 0) {
            release(&x->B);
            goto done;
        }
        if (NDOUBLES(x->B.view[3]) != 181) {
            release_codec(&x->A);
            release(&x->B);
            PyErr_SetString(PyExc_ValueError, "strip: nlerp_table needs 181 entries");
            goto done;
        }
        x->C.scratch = malloc(4 * (size_t)width * sizeof(double));
        x->codes = malloc((size_t)nf * (size_t)width * sizeof(double));
        if (!x->C.scratch || !x->codes) {
            free(x->C.scratch);
            free(x->codes);
            release_codec(&x->A);
            release(&x->B);
            PyErr_NoMemory();
            goto done;
        }
    }
    PyObject *kept = PyByteArray_FromStringAndSize(NULL, nf);
    if (!kept) goto done;
    char *kp = PyByteArray_AS_STRING(kept);
    Py_BEGIN_ALLOW_THREADS
    strip_frames(st, count, F, nf, kp);
    Py_END_ALLOW_THREADS
    PyObject *codes = PyList_New(count), *worst = PyList_New(count), *where = PyList_New(count);
    if (!codes || !worst || !where) {
        Py_XDECREF(codes);
        Py_XDECREF(worst);
        Py_XDECREF(where);
        Py_DECREF(kept);
        goto done;
    }
    for (Py_ssize_t i = 0; i < count; i++) {
        PyList_SET_ITEM(codes, i,
                        PyByteArray_FromStringAndSize(
                            (const char *)st[i].codes,
                            nf * st[i].S.width * (Py_ssize_t)sizeof(double)));
        PyList_SET_ITEM(worst, i, PyFloat_FromDouble(st[i].worst));
        PyList_SET_ITEM(where, i, PyFloat_FromDouble(st[i].where));
    }
    result = Py_BuildValue("NNNN", kept, codes, worst, where);
done:
    for (Py_ssize_t i = 0; i < made; i++) {
        free(st[i].C.scratch);
        free(st[i].codes);
        release_codec(&st[i].A);
        release(&st[i].B);
    }
    free(st);
    release(&FB);
    return result;
}

/* dense_proxy(kind, rotation, times, width, cubic, q, a, b, miss, max_pieces, max_points)
 *   -> (times bytes, values bytes, worst miss, 0.0), or the time (float) where the curve is
 *   undefined (see curve_eval), or (time, points) when more than max_points points would be
 *   needed: the start of the key interval where they run out and the points placed before. */
static PyObject *py_dense_proxy(PyObject *self, PyObject *args) {
    int kind, rotation;
    Py_ssize_t width, max_pieces, max_points;
    double miss;
    PyObject *objs[5]; /* times, cubic, q, a, b */
    if (!PyArg_ParseTuple(args, "ipOnOOOOdnn", &kind, &rotation, &objs[0], &width, &objs[1],
                          &objs[2], &objs[3], &objs[4], &miss, &max_pieces, &max_points))
        return NULL;
    Buffers B;
    if (take(&B, 5, objs, "-----") < 0) return NULL;
    const Py_buffer *V = B.view;
    Py_ssize_t n = NDOUBLES(V[0]);
    int sizes_ok = n >= 2 && width >= 1 && max_pieces >= 1 && max_points >= 1 && miss > 0;
    if (kind == CURVE_HERMITE)
        sizes_ok = sizes_ok && NDOUBLES(V[1]) == 3 * n * width && (!rotation || width == 4);
    else
        sizes_ok = sizes_ok && kind == CURVE_SQUAD && width == 4 && NDOUBLES(V[2]) == 4 * n &&
                   NDOUBLES(V[3]) == 4 * (n - 1) && NDOUBLES(V[4]) == 4 * (n - 1);
    if (!sizes_ok) return fail(&B, "dense_proxy: inconsistent sizes");
    Curve C = {kind,     kind == CURVE_SQUAD ? 1 : rotation, n, width, V[0].buf, V[1].buf,
               V[2].buf, V[3].buf,                             V[4].buf};
    Growable g = {NULL, NULL, 0, 0, max_points};
    double worst = 0.0, undefined_at = 0.0;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = dense_proxy(&C, miss, max_pieces, &g, &worst, &undefined_at);
    Py_END_ALLOW_THREADS
    release(&B);
    if (rc < 0) {
        Py_ssize_t placed = g.m;
        free(g.times);
        free(g.vals);
        if (rc == -1) return PyErr_NoMemory();
        if (rc == -3) return Py_BuildValue("dn", undefined_at, placed);
        return PyFloat_FromDouble(undefined_at);
    }
    Placement pl = {g.times, g.vals, g.m, worst, 0.0, 0.0};
    return placement_result(&pl, width);
}

static PyMethodDef methods[] = {
    {"encode_keys", py_encode_keys, METH_VARARGS,
     "encode_keys(kind, width, values, codec) -> codes: keys stored with a value codec."},
    {"decode_keys", py_decode_keys, METH_VARARGS,
     "decode_keys(kind, width, codes, codec) -> (values, lengths): what a player decodes."},
    {"strip", py_strip, METH_VARARGS,
     "strip(frames, channels) -> (kept, codes, worst, where): shared key frames."},
    {"sample_linear", py_sample_linear, METH_VARARGS,
     "sample_linear(rotation, s, v, t, out) -> ok: glTF LINEAR samples (interp's samplers)."},
    {"world_pose", py_world_pose, METH_VARARGS,
     "world_pose(parents, translation, rotation, scale, position, matrix) -> ok: forward"
     " kinematics (kinematics.world_transforms)."},
    {"piece_bounds", py_piece_bounds, METH_VARARGS,
     "piece_bounds(parents, radius, h, margin, ends, bound, start[, offsets, clusters]): the posed"
     " certificate's piece bounds (quatanim.posed)."},
    {"sigma_max", py_sigma_max, METH_VARARGS,
     "sigma_max(m, out): largest singular value of each 3x3 matrix (posed.sigma_max)."},
    {"source_rates", py_source_rates, METH_VARARGS,
     "source_rates(s, p, w_out): per-segment spatial angular velocity (rad/s) into w_out."},
    {"rows_finite_min_norm2", py_rows_finite_min_norm2, METH_VARARGS,
     "rows_finite_min_norm2(values, width) -> (finite, min squared row norm)."},
    {"prepare_rotation", py_prepare_rotation, METH_VARARGS,
     "prepare_rotation(values, out) -> (flips, max |norm-1|, ok): unit sign-continuous keys."},
    {"greedy", py_greedy, METH_VARARGS,
     "greedy(kind, s, p, w, width, tol, nlerp, max_step, bisect_steps, fit, mode, table"
     "[, lookahead[, codec[, linear]]]) -> (times, values, worst, where, rounding)."},
    {"certify_output", py_certify_output, METH_VARARGS,
     "certify_output(kind, s, p, w, width, times, values, nlerp, slack, mode, table)"
     " -> (worst, where)."},
    {"dense_proxy", py_dense_proxy, METH_VARARGS,
     "dense_proxy(kind, rotation, times, width, cubic, q, a, b, miss, max_pieces, max_points)"
     " -> (times, values, worst miss, 0.0), the time where the curve is undefined, or"
     " (time, points) where more than max_points points would be needed."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "quatanim._kernels",
    "Compiled certificate and greedy kernels (see quatanim._certify).", -1, methods,
};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
