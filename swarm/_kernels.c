/* The compiled hot paths of swarm-search (docs/design.md §3.7): eq. (4)'s sum over the gain window, its
 * tangent bounds and the bounded search for the best candidate, and a window's update, probabilities and
 * entropies.
 *
 * Why C: the expected gain needs two logarithms per cell, and NumPy's float64 log is the C library's
 * scalar one (about 9 ns a call on the 2-core machines this project is measured on; NumPy vectorises it
 * only with AVX-512). Here log and exp are written as branch-free polynomials over four lanes, which the
 * compiler maps to AVX2 (or to SSE2 pairs): a cell of eq. (4) costs about 5 ns instead of 27.
 *
 * Exactness: log is the fdlibm/musl algorithm (error below 1 ulp), exp the fdlibm one; -ffp-contract=off
 * keeps every clone (AVX2 or baseline) rounding alike, and the sums run in a fixed order, so a result does
 * not depend on the machine's vector unit. The NumPy path in swarm/gain.py is the specification; the
 * tests compare the two on random maps.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <math.h>
#include <string.h>

typedef double v4d __attribute__((vector_size(32)));
typedef uint64_t v4u __attribute__((vector_size(32)));
typedef int64_t v4i __attribute__((vector_size(32)));

#define SPLAT(x) ((v4d){(x), (x), (x), (x)})
#define USPLAT(x) ((v4u){(x), (x), (x), (x)})

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define CLONES __attribute__((target_clones("avx2", "default")))
#else
#define CLONES
#endif

/* log(x) for positive x: lanes with x = 0 give a finite value near -709, which a zero weight cancels. */
static inline __attribute__((always_inline)) v4d log4(v4d x) {
    const double ln2_hi = 6.93147180369123816490e-01, ln2_lo = 1.90821492927058770002e-10;
    const double lg1 = 6.666666666666735130e-01, lg2 = 3.999999999940941908e-01;
    const double lg3 = 2.857142874366239149e-01, lg4 = 2.222219843214978396e-01;
    const double lg5 = 1.818357216161805012e-01, lg6 = 1.531383769920937332e-01;
    const double lg7 = 1.479819860511658591e-01;
    v4u bits = (v4u)x;
    /* reduce x to 2^k (1 + f) with 1 + f in [sqrt(2)/2, sqrt(2)) */
    v4u hx = (bits >> 32) + USPLAT(0x3ff00000 - 0x3fe6a09e);
    /* k + 1023 as a double, exactly: 2^52 + n has n in its low mantissa bits */
    v4d dk = (v4d)((hx >> 20) | USPLAT(0x4330000000000000ULL)) - SPLAT(4503599627370496.0 + 1023.0);
    hx = (hx & USPLAT(0x000fffff)) + USPLAT(0x3fe6a09e);
    v4d m = (v4d)((hx << 32) | (bits & USPLAT(0xffffffffULL)));
    v4d f = m - SPLAT(1.0);
    v4d hfsq = SPLAT(0.5) * f * f;
    v4d s = f / (SPLAT(2.0) + f);
    v4d z = s * s;
    v4d w = z * z;
    v4d t1 = w * (SPLAT(lg2) + w * (SPLAT(lg4) + w * SPLAT(lg6)));
    v4d t2 = z * (SPLAT(lg1) + w * (SPLAT(lg3) + w * (SPLAT(lg5) + w * SPLAT(lg7))));
    v4d r = t2 + t1;
    return s * (hfsq + r) + dk * SPLAT(ln2_lo) - hfsq + f + dk * SPLAT(ln2_hi);
}

/* exp(x) for x in [-745, 709.7]; below -708 it returns 0, which 1/(1 + exp) cannot tell from a subnormal. */
static inline __attribute__((always_inline)) v4d exp4(v4d x) {
    const double ln2_hi = 6.93147180369123816490e-01, ln2_lo = 1.90821492927058770002e-10;
    const double inv_ln2 = 1.44269504088896338700e+00;
    const double p1 = 1.66666666666666019037e-01, p2 = -2.77777777770155933842e-03;
    const double p3 = 6.61375632143793436117e-05, p4 = -1.65339022054652515390e-06;
    const double p5 = 4.13813679705723846039e-08;
    v4i tiny = (v4i)(x < SPLAT(-708.0));
    x = (v4d)((v4i)x & ~tiny);
    /* k = round(x / ln2) by the 1.5 * 2^52 shifter (round half to even; either neighbour is exact enough) */
    v4d shifter = SPLAT(6755399441055744.0);
    v4d kd = (x * SPLAT(inv_ln2) + shifter) - shifter;
    v4d hi = x - kd * SPLAT(ln2_hi);
    v4d lo = kd * SPLAT(ln2_lo);
    v4d r = hi - lo;
    v4d t = r * r;
    v4d c = r - t * (SPLAT(p1) + t * (SPLAT(p2) + t * (SPLAT(p3) + t * (SPLAT(p4) + t * SPLAT(p5)))));
    v4d y = SPLAT(1.0) - ((lo - (r * c) / (SPLAT(2.0) - c)) - hi);
    /* y * 2^k, in two factors so that k = 1024 (x near 709.78) cannot overflow the exponent field */
    v4i k = (v4i)((v4u)(kd + shifter) & USPLAT(0xfffffffffffffULL)) - (v4i){0x8000000000000LL, 0x8000000000000LL,
                                                                              0x8000000000000LL, 0x8000000000000LL};
    v4i half = k >> 1;
    v4d scale_a = (v4d)((v4u)(half + (v4i){1023, 1023, 1023, 1023}) << 52);
    v4d scale_b = (v4d)((v4u)(k - half + (v4i){1023, 1023, 1023, 1023}) << 52);
    y = y * scale_a * scale_b;
    return (v4d)((v4i)y & ~tiny);
}

static inline __attribute__((always_inline)) v4d load4(const double *p) {
    v4d v;
    memcpy(&v, p, sizeof v);
    return v;
}

static inline __attribute__((always_inline)) void store4(double *p, v4d v) { memcpy(p, &v, sizeof v); }

/* The n values at p (n <= 4) in the first lanes, fill in the others: a run's or a row's last lanes. */
static inline __attribute__((always_inline)) v4d load_part(const double *p, int64_t n, double fill) {
    if (n >= 4) {
        return load4(p);
    }
    double lanes[4] = {fill, fill, fill, fill};
    memcpy(lanes, p, (size_t)n * sizeof(double));
    return load4(lanes);
}

static inline __attribute__((always_inline)) void store_part(double *p, v4d v, int64_t n) {
    if (n >= 4) {
        store4(p, v);
        return;
    }
    double lanes[4];
    store4(lanes, v);
    memcpy(p, lanes, (size_t)n * sizeof(double));
}

/* Σ over the window of q ln q + (1-q) ln(1-q) + P (h(Pd) - h(Pfa)), q = Pfa + P (Pd - Pfa), per centre.
 *
 * The window is a list of runs of consecutive cells; run r starts at flat offset run_start[r] from the
 * centre, holds run_length[r] cells, and its coefficients start at run_lane[r] in pfa, slope and h_slope,
 * padded to a multiple of four lanes with (Pfa, slope, h_slope) = (1, 0, 0): such a lane, whose P is read
 * as 0, adds exactly 0 (1 ln 1 + 0 ln 0 with ln 0 finite here). */
CLONES static void gain_sums(const double *padded, const int64_t *centres, Py_ssize_t n_centres,
                             const int64_t *run_start, const int64_t *run_lane, const int64_t *run_length,
                             Py_ssize_t n_runs, const double *pfa, const double *slope, const double *h_slope,
                             double *out) {
    for (Py_ssize_t c = 0; c < n_centres; c++) {
        v4d acc = SPLAT(0.0);
        for (Py_ssize_t r = 0; r < n_runs; r++) {
            const double *cells = padded + centres[c] + run_start[r];
            const int64_t lane = run_lane[r], length = run_length[r];
            for (int64_t i = 0; i < length; i += 4) {
                v4d p = load_part(cells + i, length - i, 0.0);
                v4d q = load4(pfa + lane + i) + p * load4(slope + lane + i);
                v4d not_q = SPLAT(1.0) - q;
                acc += q * log4(q) + not_q * log4(not_q) + p * load4(h_slope + lane + i);
            }
        }
        out[c] = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    }
}

static inline __attribute__((always_inline)) v4d logistic4(v4d logodds) {
    v4d e = -logodds;
    v4i below = (v4i)(e < SPLAT(700.0));
    e = (v4d)(((v4i)e & below) | ((v4i)SPLAT(700.0) & ~below));
    return SPLAT(1.0) / (SPLAT(1.0) + exp4(e));
}

#define MAX_TANGENTS 8

/* min over t of intercept[t] + Σ slopes[t, lane] P over the gain window, per centre: upper bounds of eq. (4)
 * (see swarm.scanmodel.gain_runs), at a few multiply-adds a cell instead of two logarithms.
 *
 * Inlined with a constant n_tangents (gain_bounds dispatches), the accumulators live in registers: with a
 * count known only at run time they went through memory, and each add waited for the one before it (three
 * times slower). The additions are the same, in the same order, either way. */
static inline __attribute__((always_inline)) void bounds_of(const double *padded, const int64_t *centres,
                                                            Py_ssize_t n_centres, const int64_t *run_start,
                                                            const int64_t *run_lane, const int64_t *run_length,
                                                            Py_ssize_t n_runs, const double *slopes, Py_ssize_t lanes,
                                                            const double *intercepts, const Py_ssize_t n_tangents,
                                                            double *out) {
    for (Py_ssize_t c = 0; c < n_centres; c++) {
        v4d acc[MAX_TANGENTS];
        for (Py_ssize_t t = 0; t < n_tangents; t++) {
            acc[t] = SPLAT(0.0);
        }
        for (Py_ssize_t r = 0; r < n_runs; r++) {
            const double *cells = padded + centres[c] + run_start[r];
            const int64_t lane = run_lane[r], length = run_length[r];
            for (int64_t i = 0; i < length; i += 4) {
                v4d p = load_part(cells + i, length - i, 0.0);
                for (Py_ssize_t t = 0; t < n_tangents; t++) {
                    acc[t] += p * load4(slopes + t * lanes + lane + i);
                }
            }
        }
        double best = HUGE_VAL;
        for (Py_ssize_t t = 0; t < n_tangents; t++) {
            double bound = intercepts[t] + ((acc[t][0] + acc[t][1]) + (acc[t][2] + acc[t][3]));
            best = bound < best ? bound : best;
        }
        out[c] = best;
    }
}

#define BOUNDS_OF(count)                                                                                    \
    case count:                                                                                             \
        bounds_of(padded, centres, n_centres, run_start, run_lane, run_length, n_runs, slopes, lanes, intercepts, \
                  count, out);                                                                              \
        return

CLONES static void gain_bounds(const double *padded, const int64_t *centres, Py_ssize_t n_centres,
                               const int64_t *run_start, const int64_t *run_lane, const int64_t *run_length,
                               Py_ssize_t n_runs, const double *slopes, Py_ssize_t lanes, const double *intercepts,
                               Py_ssize_t n_tangents, double *out) {
    switch (n_tangents) {
        BOUNDS_OF(1);
        BOUNDS_OF(2);
        BOUNDS_OF(3);
        BOUNDS_OF(4);
        BOUNDS_OF(5);
        BOUNDS_OF(6);
        BOUNDS_OF(7);
        BOUNDS_OF(8);
    default:
        return; /* tangent_count admits 1 to MAX_TANGENTS */
    }
}

/* The index of the best candidate as swarm.gain.best_candidate(expected_gain(...), resolution) finds it,
 * computing eq. (4) only where a candidate's tangent bound leaves it a chance (swarm.gain.best_gain_candidate
 * documents the rule; the gains are the same doubles as expected_gain's). Returns -1 if out of memory. */
static Py_ssize_t best_gain(const double *padded, const int64_t *centres, Py_ssize_t n_centres,
                            const int64_t *run_start, const int64_t *run_lane, const int64_t *run_length,
                            Py_ssize_t n_runs, const double *pfa, const double *slope, const double *h_slope,
                            const double *slopes, Py_ssize_t lanes, const double *intercepts, Py_ssize_t n_tangents,
                            double h_pfa_sum, double scale, double resolution, double margin) {
    double *bounds = PyMem_Malloc((size_t)n_centres * 2 * sizeof(double));
    Py_ssize_t *order = PyMem_Malloc((size_t)n_centres * sizeof(Py_ssize_t));
    if (!bounds || !order) {
        PyMem_Free(bounds);
        PyMem_Free(order);
        return -1;
    }
    double *gains = bounds + n_centres;
    gain_bounds(padded, centres, n_centres, run_start, run_lane, run_length, n_runs, slopes, lanes, intercepts,
                n_tangents, bounds);
    for (Py_ssize_t i = 0; i < n_centres; i++) {
        bounds[i] /= -scale;
        gains[i] = -HUGE_VAL;
        /* insertion sort, descending by bound, stable: a few candidates */
        Py_ssize_t j = i;
        while (j > 0 && bounds[order[j - 1]] < bounds[i]) {
            order[j] = order[j - 1];
            j--;
        }
        order[j] = i;
    }
    double slack = resolution + margin / -scale, best = -HUGE_VAL;
    for (Py_ssize_t k = 0; k < n_centres; k++) {
        Py_ssize_t i = order[k];
        if (bounds[i] < best - slack) {
            break;
        }
        double sum;
        gain_sums(padded, centres + i, 1, run_start, run_lane, run_length, n_runs, pfa, slope, h_slope, &sum);
        sum += h_pfa_sum;
        gains[i] = sum / scale;
        best = gains[i] > best ? gains[i] : best;
    }
    Py_ssize_t chosen = 0;
    for (Py_ssize_t i = 0; i < n_centres; i++) {
        if (gains[i] >= best - resolution) {
            chosen = i;
            break;
        }
    }
    PyMem_Free(bounds);
    PyMem_Free(order);
    return chosen;
}

/* dst[i, j] = 1 / (1 + exp(min(-src[i, j], 700))): eq. (2)-(3)'s probabilities from log-odds, row by row. */
static inline __attribute__((always_inline)) void logistic_row(const double *s, double *d, Py_ssize_t columns) {
    for (Py_ssize_t j = 0; j < columns; j += 4) {
        store_part(d + j, logistic4(load_part(s + j, columns - j, 0.0)), columns - j);
    }
}

CLONES static void logistic_rows(const double *src, Py_ssize_t src_stride, double *dst, Py_ssize_t dst_stride,
                                 Py_ssize_t rows, Py_ssize_t columns) {
    for (Py_ssize_t i = 0; i < rows; i++) {
        logistic_row(src + i * src_stride, dst + i * dst_stride, columns);
    }
}

/* The running maximum of four lanes, and whether a lane ever held a NaN: a max is exact in any order, so
 * four lanes give NumPy's max, NaN included (NumPy's max is NaN if any value is). */
typedef struct {
    v4d best;
    v4i nan;
} Max4;

static inline __attribute__((always_inline)) void max4_add(Max4 *m, v4d v) {
    v4i above = (v4i)(v > m->best);
    m->best = (v4d)(((v4i)v & above) | ((v4i)m->best & ~above));
    m->nan |= (v4i)(v != v);
}

static inline __attribute__((always_inline)) double max4_value(const Max4 *m) {
    if (m->nan[0] | m->nan[1] | m->nan[2] | m->nan[3]) {
        return NAN;
    }
    double a = m->best[0] > m->best[1] ? m->best[0] : m->best[1];
    double b = m->best[2] > m->best[3] ? m->best[2] : m->best[3];
    return a > b ? a : b;
}

#define MAX4_START {SPLAT(-HUGE_VAL), {0, 0, 0, 0}}

/* The largest l + d over a window: whether a batch of scans could reach the declaration threshold. */
CLONES static double window_max(const double *l, Py_ssize_t l_stride, const double *d, Py_ssize_t d_stride,
                                Py_ssize_t rows, Py_ssize_t columns) {
    Max4 m = MAX4_START;
    for (Py_ssize_t i = 0; i < rows; i++) {
        const double *a = l + i * l_stride, *b = d + i * d_stride;
        for (Py_ssize_t j = 0; j < columns; j += 4) {
            /* a row's last lanes: -inf + 0 leaves the maximum alone */
            max4_add(&m, load_part(a + j, columns - j, -HUGE_VAL) + load_part(b + j, columns - j, 0.0));
        }
    }
    return max4_value(&m);
}

/* l += d (and own += d when own is given), then P = logistic(l): one pass over the window of an update.
 * Returns the largest l after it (a single scan's threshold check, done in the same pass). */
CLONES static double window_add(double *l, Py_ssize_t l_stride, double *own, Py_ssize_t own_stride, const double *d,
                                Py_ssize_t d_stride, double *p, Py_ssize_t p_stride, Py_ssize_t rows,
                                Py_ssize_t columns) {
    Max4 m = MAX4_START;
    for (Py_ssize_t i = 0; i < rows; i++) {
        double *li = l + i * l_stride, *pi = p + i * p_stride;
        const double *di = d + i * d_stride;
        if (own) {
            double *oi = own + i * own_stride;
            for (Py_ssize_t j = 0; j < columns; j++) {
                oi[j] += di[j];
            }
        }
        for (Py_ssize_t j = 0; j < columns; j++) {
            li[j] += di[j];
        }
        for (Py_ssize_t j = 0; j < columns; j += 4) {
            max4_add(&m, load_part(li + j, columns - j, -HUGE_VAL));
        }
        logistic_row(li, pi, columns);
    }
    return max4_value(&m);
}

/* Binary entropy in bits of cells of known P: (-ln(1 - min(P, 1-P)) + |l| min(P, 1-P)) / ln 2, the form of
 * swarm.threatmap.entropy_from; 1 exactly at the prior (l = 0, P = 1/2). */
static inline __attribute__((always_inline)) v4d entropy4(v4d logodds, v4d p) {
    v4d other = SPLAT(1.0) - p;
    v4i lower = (v4i)(p < other);
    v4d small = (v4d)(((v4i)p & lower) | ((v4i)other & ~lower));
    v4d magnitude = (v4d)((v4u)logodds & USPLAT(0x7fffffffffffffffULL));
    return (magnitude * small - log4(SPLAT(1.0) - small)) / SPLAT(0.6931471805599453);
}

CLONES static void entropy_rows(const double *logodds, Py_ssize_t l_stride, const double *p, Py_ssize_t p_stride,
                                double *dst, Py_ssize_t dst_stride, Py_ssize_t rows, Py_ssize_t columns) {
    for (Py_ssize_t i = 0; i < rows; i++) {
        const double *l = logodds + i * l_stride, *q = p + i * p_stride;
        double *d = dst + i * dst_stride;
        for (Py_ssize_t j = 0; j < columns; j += 4) {
            Py_ssize_t n = columns - j;
            store_part(d + j, entropy4(load_part(l + j, n, 0.0), load_part(q + j, n, 0.5)), n);
        }
    }
}

/* ---- Python bindings: buffers are checked for type, shape and bounds before any work. ---- */

typedef struct {
    Py_buffer view;
    int held;
} Buffer;

static int get_buffer(PyObject *obj, Buffer *b, const char *name, char kind, int writable, int ndim) {
    int flags = PyBUF_FORMAT | PyBUF_STRIDES | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) {
        return -1;
    }
    b->held = 1;
    const char *format = b->view.format ? b->view.format : "B";
    if (*format == '<' || *format == '=' || *format == '@') {
        format++;
    }
    int ok_kind = kind == 'd' ? strcmp(format, "d") == 0
                              : (strcmp(format, "q") == 0 || strcmp(format, "l") == 0) && b->view.itemsize == 8;
    if (!ok_kind || b->view.ndim != ndim || b->view.strides[ndim - 1] != 8) {
        PyErr_Format(PyExc_ValueError, "%s must be a %dD %s array with contiguous rows", name, ndim,
                     kind == 'd' ? "float64" : "int64");
        return -1;
    }
    if (ndim == 2 && (b->view.strides[0] % 8 != 0 || b->view.strides[0] < 0)) {
        PyErr_Format(PyExc_ValueError, "%s must have positive row strides", name);
        return -1;
    }
    return 0;
}

static void release(Buffer *buffers, int n) {
    for (int i = 0; i < n; i++) {
        if (buffers[i].held) {
            PyBuffer_Release(&buffers[i].view);
        }
    }
}

static Py_ssize_t length_of(const Buffer *b) { return b->view.shape[0]; }

/* What a binding takes: each array argument's name, kind ('d' float64, 'q' int64), dimensions, whether it is
 * written, and whether it may be None. */
typedef struct {
    const char *name;
    char kind;
    int ndim;
    int writable;
    int optional;
} ArraySpec;

/* The argument count checked, then the buffers of the first n_arrays arguments taken; -1 with the error set.
 * The caller releases what was taken, on every path. */
static int take_arrays(const char *function, PyObject *const *args, Py_ssize_t nargs, Py_ssize_t expected,
                       const ArraySpec *spec, int n_arrays, Buffer *b) {
    if (nargs != expected) {
        PyErr_Format(PyExc_TypeError, "%s takes %zd arguments (%zd given)", function, expected, nargs);
        return -1;
    }
    for (int i = 0; i < n_arrays; i++) {
        if (spec[i].optional && args[i] == Py_None) {
            continue;
        }
        if (get_buffer(args[i], &b[i], spec[i].name, spec[i].kind, spec[i].writable, spec[i].ndim) < 0) {
            return -1;
        }
    }
    return 0;
}

/* The count float arguments from args[first] on, into out; -1 with the error set. */
static int take_numbers(PyObject *const *args, Py_ssize_t first, int count, double *out) {
    for (int i = 0; i < count; i++) {
        out[i] = PyFloat_AsDouble(args[first + i]);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            return -1;
        }
    }
    return 0;
}

/* Every 2D buffer held in b[1 .. n-1] has b[0]'s shape; -1 naming the first that has not. */
static int same_shapes(const char *function, const ArraySpec *spec, const Buffer *b, int n) {
    for (int i = 1; i < n; i++) {
        if (b[i].held &&
            (b[i].view.shape[0] != b[0].view.shape[0] || b[i].view.shape[1] != b[0].view.shape[1])) {
            PyErr_Format(PyExc_ValueError, "%s: %s and %s differ in shape", function, spec[i].name, spec[0].name);
            return -1;
        }
    }
    return 0;
}

/* A window's row stride in elements (get_buffer checked it is a whole number of float64). */
static Py_ssize_t row_stride(const Buffer *b) { return b->view.strides[0] / 8; }

/* The window argument spec shared by gain_sums, gain_bounds and best_gain: the map, centres and runs. */
#define WINDOW_SPEC {"padded", 'd', 1, 0, 0}, {"centres", 'q', 1, 0, 0}, {"run_start", 'q', 1, 0, 0}, \
    {"run_lane", 'q', 1, 0, 0}, {"run_length", 'q', 1, 0, 0}

/* The checks both window sums share: run arrays against the coefficients, and every window inside the map. */
static int check_windows(const Buffer *padded, const Buffer *centres, const Buffer *start, const Buffer *lane,
                         const Buffer *length, Py_ssize_t lanes, const char *name) {
    Py_ssize_t size = length_of(padded), n_centres = length_of(centres), n_runs = length_of(start);
    if (length_of(lane) != n_runs || length_of(length) != n_runs) {
        PyErr_Format(PyExc_ValueError, "%s: run_start, run_lane and run_length disagree in length", name);
        return -1;
    }
    const int64_t *s = start->view.buf, *l = lane->view.buf, *n = length->view.buf, *c = centres->view.buf;
    int64_t lo = INT64_MAX, hi = INT64_MIN;
    for (Py_ssize_t r = 0; r < n_runs; r++) {
        if (n[r] < 0 || l[r] < 0 || n[r] > lanes || l[r] > lanes || s[r] < -size || s[r] > size ||
            l[r] + ((n[r] + 3) / 4) * 4 > lanes) {
            PyErr_Format(PyExc_ValueError, "%s: a run falls outside the coefficient arrays or the map", name);
            return -1;
        }
        if (n[r] > 0) {
            lo = s[r] < lo ? s[r] : lo;
            hi = s[r] + n[r] > hi ? s[r] + n[r] : hi;
        }
    }
    for (Py_ssize_t i = 0; i < n_centres && lo <= hi; i++) {
        /* c[i] first, so that c[i] + lo and c[i] + hi cannot overflow */
        if (c[i] < 0 || c[i] > size || c[i] + lo < 0 || c[i] + hi > size) {
            PyErr_Format(PyExc_ValueError, "%s: a centre's window falls outside the padded map", name);
            return -1;
        }
    }
    return 0;
}

/* pfa, slope and h_slope (eq. 4's coefficients) of one length: the lanes, or -1 with the error set. */
static Py_ssize_t coefficient_lanes(const Buffer *pfa, const Buffer *slope, const Buffer *h_slope, const char *name) {
    Py_ssize_t lanes = length_of(pfa);
    if (length_of(slope) != lanes || length_of(h_slope) != lanes) {
        PyErr_Format(PyExc_ValueError, "%s: coefficient arrays disagree in length", name);
        return -1;
    }
    return lanes;
}

/* slopes (1 to MAX_TANGENTS C-contiguous rows of lanes) and one intercept per row: the number of tangents, or
 * -1 with the error set. */
static Py_ssize_t tangent_count(const Buffer *slopes, const Buffer *intercepts, const char *name) {
    Py_ssize_t n_tangents = slopes->view.shape[0], lanes = slopes->view.shape[1];
    if (slopes->view.strides[0] != lanes * 8) {
        PyErr_Format(PyExc_ValueError, "%s: slopes must be C-contiguous", name);
        return -1;
    }
    if (n_tangents < 1 || n_tangents > MAX_TANGENTS || length_of(intercepts) != n_tangents) {
        PyErr_Format(PyExc_ValueError, "%s: 1 to 8 tangents, as many intercepts as rows of slopes", name);
        return -1;
    }
    return n_tangents;
}

PyDoc_STRVAR(gain_sums_doc,
             "gain_sums(padded, centres, run_start, run_lane, run_length, pfa, slope, h_slope, out)\n\n"
             "Sum over the gain window of q ln q + (1-q) ln(1-q) + P (h(Pd) - h(Pfa)) for each centre (a flat "
             "index into the C-contiguous padded map), written to out; see swarm.scanmodel.GainRuns.");

static PyObject *py_gain_sums(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    static const ArraySpec spec[] = {WINDOW_SPEC, {"pfa", 'd', 1, 0, 0}, {"slope", 'd', 1, 0, 0},
                                     {"h_slope", 'd', 1, 0, 0}, {"out", 'd', 1, 1, 0}};
    Buffer b[9] = {{{0}, 0}};
    PyObject *result = NULL;
    if (take_arrays("gain_sums", args, nargs, 9, spec, 9, b) < 0) {
        goto done;
    }
    Py_ssize_t lanes = coefficient_lanes(&b[5], &b[6], &b[7], "gain_sums");
    if (lanes < 0) {
        goto done;
    }
    if (length_of(&b[8]) != length_of(&b[1])) {
        PyErr_SetString(PyExc_ValueError, "gain_sums: out and centres disagree in length");
        goto done;
    }
    if (check_windows(&b[0], &b[1], &b[2], &b[3], &b[4], lanes, "gain_sums") < 0) {
        goto done;
    }
    gain_sums(b[0].view.buf, b[1].view.buf, length_of(&b[1]), b[2].view.buf, b[3].view.buf, b[4].view.buf,
              length_of(&b[2]), b[5].view.buf, b[6].view.buf, b[7].view.buf, b[8].view.buf);
    result = Py_None;
    Py_INCREF(result);
done:
    release(b, 9);
    return result;
}

PyDoc_STRVAR(gain_bounds_doc,
             "gain_bounds(padded, centres, run_start, run_lane, run_length, slopes, intercepts, out)\n\n"
             "min over t of intercepts[t] + sum of slopes[t] * P over each centre's gain window (slopes: 2D, one "
             "row of lanes per tangent, at most 8), written to out; see swarm.scanmodel.gain_runs.");

static PyObject *py_gain_bounds(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    static const ArraySpec spec[] = {WINDOW_SPEC, {"slopes", 'd', 2, 0, 0}, {"intercepts", 'd', 1, 0, 0},
                                     {"out", 'd', 1, 1, 0}};
    Buffer b[8] = {{{0}, 0}};
    PyObject *result = NULL;
    if (take_arrays("gain_bounds", args, nargs, 8, spec, 8, b) < 0) {
        goto done;
    }
    Py_ssize_t n_tangents = tangent_count(&b[5], &b[6], "gain_bounds"), lanes = b[5].view.shape[1];
    if (n_tangents < 0) {
        goto done;
    }
    if (length_of(&b[7]) != length_of(&b[1])) {
        PyErr_SetString(PyExc_ValueError, "gain_bounds: out and centres disagree in length");
        goto done;
    }
    if (check_windows(&b[0], &b[1], &b[2], &b[3], &b[4], lanes, "gain_bounds") < 0) {
        goto done;
    }
    gain_bounds(b[0].view.buf, b[1].view.buf, length_of(&b[1]), b[2].view.buf, b[3].view.buf, b[4].view.buf,
                length_of(&b[2]), b[5].view.buf, lanes, b[6].view.buf, n_tangents, b[7].view.buf);
    result = Py_None;
    Py_INCREF(result);
done:
    release(b, 8);
    return result;
}

PyDoc_STRVAR(best_gain_doc,
             "best_gain(padded, centres, run_start, run_lane, run_length, pfa, slope, h_slope, slopes, intercepts, "
             "h_pfa_sum, scale, resolution, margin) -> int\n\n"
             "The index of the best centre by eq. (4), ties within resolution to the first, computing the gain only "
             "where the tangent bound allows a win; see swarm.gain.best_gain_candidate.");

static PyObject *py_best_gain(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    static const ArraySpec spec[] = {WINDOW_SPEC, {"pfa", 'd', 1, 0, 0}, {"slope", 'd', 1, 0, 0},
                                     {"h_slope", 'd', 1, 0, 0}, {"slopes", 'd', 2, 0, 0},
                                     {"intercepts", 'd', 1, 0, 0}};
    Buffer b[10] = {{{0}, 0}};
    PyObject *result = NULL;
    double numbers[4];
    if (take_arrays("best_gain", args, nargs, 14, spec, 10, b) < 0 || take_numbers(args, 10, 4, numbers) < 0) {
        goto done;
    }
    if (!(numbers[1] < 0.0) || !(numbers[2] >= 0.0) || !(numbers[3] >= 0.0)) {
        PyErr_SetString(PyExc_ValueError, "best_gain: scale must be < 0, resolution and margin >= 0");
        goto done;
    }
    Py_ssize_t lanes = coefficient_lanes(&b[5], &b[6], &b[7], "best_gain");
    Py_ssize_t n_tangents = lanes < 0 ? -1 : tangent_count(&b[8], &b[9], "best_gain");
    if (n_tangents < 0) {
        goto done;
    }
    if (b[8].view.shape[1] != lanes) {
        PyErr_SetString(PyExc_ValueError, "best_gain: slopes and the coefficient arrays disagree in length");
        goto done;
    }
    if (length_of(&b[1]) < 1) {
        PyErr_SetString(PyExc_ValueError, "best_gain: centres must not be empty");
        goto done;
    }
    if (check_windows(&b[0], &b[1], &b[2], &b[3], &b[4], lanes, "best_gain") < 0) {
        goto done;
    }
    Py_ssize_t chosen = best_gain(b[0].view.buf, b[1].view.buf, length_of(&b[1]), b[2].view.buf, b[3].view.buf,
                                  b[4].view.buf, length_of(&b[2]), b[5].view.buf, b[6].view.buf, b[7].view.buf,
                                  b[8].view.buf, lanes, b[9].view.buf, n_tangents, numbers[0], numbers[1], numbers[2],
                                  numbers[3]);
    result = chosen < 0 ? PyErr_NoMemory() : PyLong_FromSsize_t(chosen);
done:
    release(b, 10);
    return result;
}

PyDoc_STRVAR(logistic_doc,
             "logistic(logodds, out)\n\n"
             "out = 1 / (1 + exp(min(-logodds, 700))) for two 2D float64 arrays of one shape with contiguous "
             "rows (views into larger maps allowed); swarm.threatmap.probability is the specification.");

static PyObject *py_logistic(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    static const ArraySpec spec[] = {{"logodds", 'd', 2, 0, 0}, {"out", 'd', 2, 1, 0}};
    Buffer b[2] = {{{0}, 0}, {{0}, 0}};
    PyObject *result = NULL;
    if (take_arrays("logistic", args, nargs, 2, spec, 2, b) < 0 || same_shapes("logistic", spec, b, 2) < 0) {
        goto done;
    }
    logistic_rows(b[0].view.buf, row_stride(&b[0]), b[1].view.buf, row_stride(&b[1]), b[0].view.shape[0],
                  b[0].view.shape[1]);
    result = Py_None;
    Py_INCREF(result);
done:
    release(b, 2);
    return result;
}

PyDoc_STRVAR(entropy_doc,
             "entropy_bits(logodds, p, out)\n\n"
             "out = the binary entropy in bits of cells with log-odds logodds and probabilities p (three 2D float64 "
             "arrays of one shape with contiguous rows); swarm.threatmap.entropy_from is the specification.");

static PyObject *py_entropy_bits(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    static const ArraySpec spec[] = {{"logodds", 'd', 2, 0, 0}, {"p", 'd', 2, 0, 0}, {"out", 'd', 2, 1, 0}};
    Buffer b[3] = {{{0}, 0}, {{0}, 0}, {{0}, 0}};
    PyObject *result = NULL;
    if (take_arrays("entropy_bits", args, nargs, 3, spec, 3, b) < 0 || same_shapes("entropy_bits", spec, b, 3) < 0) {
        goto done;
    }
    entropy_rows(b[0].view.buf, row_stride(&b[0]), b[1].view.buf, row_stride(&b[1]), b[2].view.buf,
                 row_stride(&b[2]), b[0].view.shape[0], b[0].view.shape[1]);
    result = Py_None;
    Py_INCREF(result);
done:
    release(b, 3);
    return result;
}

PyDoc_STRVAR(window_max_doc, "window_max(logodds, delta) -> float\n\nmax(logodds + delta) over two 2D float64 "
                             "arrays of one shape with contiguous rows (-inf when empty).");

static PyObject *py_window_max(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    static const ArraySpec spec[] = {{"logodds", 'd', 2, 0, 0}, {"delta", 'd', 2, 0, 0}};
    Buffer b[2] = {{{0}, 0}, {{0}, 0}};
    PyObject *result = NULL;
    if (take_arrays("window_max", args, nargs, 2, spec, 2, b) < 0 || same_shapes("window_max", spec, b, 2) < 0) {
        goto done;
    }
    result = PyFloat_FromDouble(window_max(b[0].view.buf, row_stride(&b[0]), b[1].view.buf, row_stride(&b[1]),
                                           b[0].view.shape[0], b[0].view.shape[1]));
done:
    release(b, 2);
    return result;
}

PyDoc_STRVAR(window_add_doc,
             "window_add(logodds, own, delta, p) -> float\n\n"
             "logodds += delta, own += delta (own may be None), p = logistic(logodds): 2D float64 arrays of one "
             "shape with contiguous rows; the same arithmetic as NumPy's in-place adds and swarm.threatmap.probability. "
             "Returns max(logodds) after the update (NaN if any is NaN).");

static PyObject *py_window_add(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    static const ArraySpec spec[] = {
        {"logodds", 'd', 2, 1, 0}, {"own", 'd', 2, 1, 1}, {"delta", 'd', 2, 0, 0}, {"p", 'd', 2, 1, 0}};
    Buffer b[4] = {{{0}, 0}, {{0}, 0}, {{0}, 0}, {{0}, 0}};
    PyObject *result = NULL;
    if (take_arrays("window_add", args, nargs, 4, spec, 4, b) < 0 || same_shapes("window_add", spec, b, 4) < 0) {
        goto done;
    }
    result = PyFloat_FromDouble(window_add(b[0].view.buf, row_stride(&b[0]), b[1].held ? b[1].view.buf : NULL,
                                           b[1].held ? row_stride(&b[1]) : 0, b[2].view.buf, row_stride(&b[2]),
                                           b[3].view.buf, row_stride(&b[3]), b[0].view.shape[0], b[0].view.shape[1]));
done:
    release(b, 4);
    return result;
}

/* Cells reached by jumps from (x, y): for each j, rint(x + length/R0 cos θ), rint(y + length/R0 sin θ), the
 * libm values NumPy's complex exp gives (eq. 6's jump, section III.C); written to cells[rows[j]]. rows is then
 * compacted in place to the rows whose cell is off the b x b grid, and their number returned. */
static Py_ssize_t jump_cells(const double *lengths, const double *angles, Py_ssize_t n, double x, double y, double r0,
                             double b, int64_t *cells, int64_t *rows) {
    Py_ssize_t off = 0;
    for (Py_ssize_t j = 0; j < n; j++) {
        double reach = lengths[j] / r0;
        double cx = rint(x + reach * cos(angles[j])), cy = rint(y + reach * sin(angles[j]));
        int64_t row = rows[j];
        cells[2 * row] = (int64_t)cx;
        cells[2 * row + 1] = (int64_t)cy;
        if (cx < 0.0 || cx >= b || cy < 0.0 || cy >= b) {
            rows[off++] = row;
        }
    }
    return off;
}

PyDoc_STRVAR(jump_cells_doc,
             "jump_cells(lengths, angles, cells, rows, x, y, R0, b) -> int\n\n"
             "For each j, the cell (rint(x + lengths[j]/R0 cos angles[j]), rint(y + lengths[j]/R0 sin angles[j])) "
             "is written to the row rows[j] of cells, an (N, 2) int64 array; rows (int64, as long as lengths and "
             "angles) is then compacted in place to the rows whose cell is off the b x b grid, and their number "
             "returned. swarm.policies.jump_candidates is the specification.");

static PyObject *py_jump_cells(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    static const ArraySpec spec[] = {
        {"lengths", 'd', 1, 0, 0}, {"angles", 'd', 1, 0, 0}, {"cells", 'q', 2, 1, 0}, {"rows", 'q', 1, 1, 0}};
    Buffer b[4] = {{{0}, 0}, {{0}, 0}, {{0}, 0}, {{0}, 0}};
    PyObject *result = NULL;
    double numbers[4];
    if (take_arrays("jump_cells", args, nargs, 8, spec, 4, b) < 0 || take_numbers(args, 4, 4, numbers) < 0) {
        goto done;
    }
    if (!(numbers[2] > 0.0) || !(numbers[3] >= 1.0)) {
        PyErr_SetString(PyExc_ValueError, "jump_cells: R0 must be > 0 and b >= 1");
        goto done;
    }
    Py_ssize_t n = length_of(&b[0]), n_cells = length_of(&b[2]);
    if (length_of(&b[1]) != n || length_of(&b[3]) != n) {
        PyErr_SetString(PyExc_ValueError, "jump_cells: lengths, angles and rows differ in length");
        goto done;
    }
    if (b[2].view.shape[1] != 2 || b[2].view.strides[0] != 16) {
        PyErr_SetString(PyExc_ValueError, "jump_cells: cells must be a C-contiguous (N, 2) array");
        goto done;
    }
    int64_t *rows = b[3].view.buf;
    for (Py_ssize_t j = 0; j < n; j++) {
        if (rows[j] < 0 || rows[j] >= n_cells) {
            PyErr_SetString(PyExc_ValueError, "jump_cells: a row is outside cells");
            goto done;
        }
    }
    result = PyLong_FromSsize_t(jump_cells(b[0].view.buf, b[1].view.buf, n, numbers[0], numbers[1], numbers[2],
                                           numbers[3], b[2].view.buf, rows));
done:
    release(b, 4);
    return result;
}

static PyMethodDef methods[] = {
    {"gain_sums", (PyCFunction)(void (*)(void))py_gain_sums, METH_FASTCALL, gain_sums_doc},
    {"gain_bounds", (PyCFunction)(void (*)(void))py_gain_bounds, METH_FASTCALL, gain_bounds_doc},
    {"best_gain", (PyCFunction)(void (*)(void))py_best_gain, METH_FASTCALL, best_gain_doc},
    {"logistic", (PyCFunction)(void (*)(void))py_logistic, METH_FASTCALL, logistic_doc},
    {"entropy_bits", (PyCFunction)(void (*)(void))py_entropy_bits, METH_FASTCALL, entropy_doc},
    {"window_max", (PyCFunction)(void (*)(void))py_window_max, METH_FASTCALL, window_max_doc},
    {"window_add", (PyCFunction)(void (*)(void))py_window_add, METH_FASTCALL, window_add_doc},
    {"jump_cells", (PyCFunction)(void (*)(void))py_jump_cells, METH_FASTCALL, jump_cells_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "swarm._kernels", "The compiled hot paths of swarm-search (see swarm/_kernels.c).",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
