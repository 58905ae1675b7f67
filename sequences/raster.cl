// Row spans of one convex object from its pose, and weighted sums over the mirrors they light:
// sequences/raster.py's kernel, the same arithmetic as sequences/renderer.py's _row_runs (the
// numpy reference it is tested against, bit for bit).
//
// One work item per frame, row after row of the frame's box (the rows its object can reach).
// For each of a row's SS subsample rows it computes the span [lo, hi] of dx the shape covers
// (shapes.py's row_span_px) and the subsample columns j_lo..j_hi inside it; mirrors inside
// every non-empty subsample row's span (the core) are lit when SS·k subsamples light them, the
// partly covered ones (the edges) are counted one by one. Then, for each of the N_MAPS integer
// weight maps W (768 × 1024, stored interleaved: a mirror's N_MAPS weights side by side, with
// their row prefix sums C), it adds W over the row's lit mirrors: C[b] − C[a] over the core,
// W[col] at each lit edge mirror. Out: the frame's N_MAPS sums and the box rows and columns
// its lit mirrors take.
//
// Compiled with SHAPE (0 disk, 1 rectangle, 2 ellipse), SS, VW, LANES (0, 1, .., VW − 1),
// N_MAPS, N_OUT and TRUTH (below), MAP_T (int or long: what the prefix sums need), MAP_ROWS
// (768, or 1 for maps the same on every row) and the geometry's GRID_N, ROW0, SUPER, DMD_COLS. Doubles throughout
// and no contraction into fused multiply-adds: every operation is the IEEE one numpy does, in
// the same order.

#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#pragma OPENCL FP_CONTRACT OFF

#define BIG 32767

// The SS subsample rows of a mirror row are the VW lanes of one vector (VW: 2, 4, 8 or 16, the
// smallest >= SS; lanes from SS on are masked empty), so each division is one vector division.
#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
typedef CAT(double, VW) dv;
typedef CAT(long, VW) lv;
typedef CAT(int, VW) iv;
#define VLOAD CAT(vload, VW)
#define VSTORE CAT(vstore, VW)
#define TO_INT CAT(convert_int, VW)
#define TO_DOUBLE CAT(convert_double, VW)
// a reduction over the lanes of an iv
#define ADD(a, b) ((a) + (b))
#define R2(op, v) op((v).s0, (v).s1)
#define R4(op, v) op(R2(op, (v).lo), R2(op, (v).hi))
#define R8(op, v) op(R4(op, (v).lo), R4(op, (v).hi))
#define R16(op, v) op(R8(op, (v).lo), R8(op, (v).hi))
#define RED(op, v) CAT(R, VW)(op, v)
// min and max of values that are never NaN (PoCL's fmin and fmax handle NaN, slowly)
#define MIN(a, b) select((dv)(b), (dv)(a), (a) < (b))
#define MAX(a, b) select((dv)(b), (dv)(a), (a) > (b))

// _slab(p, q, w): the interval of dx with |p·dx + q| <= w (p the frame's, one for all lanes)
inline void slab(double p, dv q, double w, dv *lo, dv *hi) {
    if (fabs(p) < 1e-12) {
        lv keep = fabs(q) <= w;
        *lo = select((dv)INFINITY, (dv)-INFINITY, keep);
        *hi = select((dv)-INFINITY, (dv)INFINITY, keep);
    } else {
        dv a = (-w - q) / p, b = (w - q) / p;
        *lo = MIN(a, b);
        *hi = MAX(a, b);
    }
}

// shapes.py's row_span_px at offsets dy; f: the frame's pose terms, k0..k2: the shape's
inline void row_span(dv dy, global const double *f, double k0, double k1, double k2,
                     dv *lo, dv *hi) {
#if SHAPE == 0  // disk: k0 = r, k1 = r²
    dv w = sqrt(MAX(k1 - dy * dy, 0.0));
    lv hit = fabs(dy) <= k0;
    *lo = select((dv)INFINITY, -w, hit);
    *hi = select((dv)-INFINITY, w, hit);
#elif SHAPE == 1  // rectangle: k0 = width / 2, k1 = height / 2; f = (cos θ, sin θ)
    double c = f[0], s = f[1];
    dv lo_u, hi_u, lo_v, hi_v;
    slab(c, dy * s, k0, &lo_u, &hi_u);
    slab(-s, dy * c, k1, &lo_v, &hi_v);
    *lo = MAX(lo_u, lo_v);
    *hi = MIN(hi_u, hi_v);
#else  // ellipse: k2 = 1/a² − 1/b²; f = (cos θ, sin θ, c²/a² + s²/b², s²/a² + c²/b²)
    double c = f[0], s = f[1], a = f[2];
    dv b = 2.0 * dy * c * s * k2;
    dv cc = dy * dy * f[3] - 1.0;
    dv disc = b * b - 4.0 * a * cc;
    dv root = sqrt(MAX(disc, 0.0));
    lv hit = disc >= 0;
    *lo = select((dv)INFINITY, (-b - root) / (2.0 * a), hit);
    *hi = select((dv)-INFINITY, (-b + root) / (2.0 * a), hit);
#endif
}

// The arguments every kernel and row_sums take: a launch's frames, the shape, the maps.
#define FRAME_ARGS                                                                              \
    const int n_rows, const int n_cols,                                                         \
    global const double *offsets, /* (n_rows, VW) subsample row offsets in mirrors */           \
    global const long *rows0, global const long *cols0, /* (n,) each frame's box origin */      \
    global const double *y_px, /* (n,) the object's y (moment px) */                            \
    global const double *dx0, /* (n,) x of the box's first subsample column − the object's x */ \
    global const double *step, /* (n,) the subsample pitch in px */                             \
    global const double *pose, /* (n, 4) the frame's pose terms (row_span) */                   \
    const double k0, const double k1, const double k2, /* the shape's constants */              \
    const double scale, /* brightness / SS²: a mirror is lit at count·scale >= 0.5 */           \
    global const MAP_T *prefix, /* (MAP_ROWS, DMD_COLS + 1, N_MAPS) row prefix sums of W */     \
    global const MAP_T *weights /* (MAP_ROWS, DMD_COLS, N_MAPS) W */
#define FRAME_ARG_NAMES                                                                          \
    n_rows, n_cols, offsets, rows0, cols0, y_px, dx0, step, pose, k0, k1, k2, scale, prefix, weights

// Row r of frame i: adds Σ W over its lit mirrors to acc and widens [first, last) by them.
inline void row_sums(const int i, const int r,
    FRAME_ARGS,
    long *acc, int *first, int *last)
{
    const int limit = n_cols * SS;
    const long row = rows0[i] + r;
    const double y = y_px[i], x0 = dx0[i], pitch = step[i];
    global const double *f = pose + 4 * (long)i;
    iv ja, jb;  // each subsample row's j_lo, j_hi
    {
        dv sub_row = (double)rows0[i] + VLOAD(r, offsets);
        dv ys = (GRID_N + 0.5) - ((sub_row - ROW0) + 0.5) / SUPER;
        dv lo, hi;
        row_span(ys - y, f, k0, k1, k2, &lo, &hi);
        // clip(ceil(x), 0, limit) and clip(floor(x), -1, limit - 1), x clamped first into a
        // range where truncation to int is exact (ceil and floor are monotonic: the clip is
        // unchanged); ceil and floor from the truncation (PoCL's own are far slower)
        dv a = MIN(MAX((lo - x0) / pitch, -1.0), (double)(limit + 1));
        dv b = MIN(MAX((hi - x0) / pitch, -2.0), (double)limit);
        ja = TO_INT(a);
        jb = TO_INT(b);
        ja -= TO_INT(TO_DOUBLE(ja) < a);  // a comparison is -1 where true
        jb += TO_INT(TO_DOUBLE(jb) > b);
        const iv pad = (iv)(LANES) >= SS;  // the lanes past SS: empty
        ja = select(clamp(ja, 0, limit), (iv)limit, pad);
        jb = select(clamp(jb, -1, limit - 1), (iv)-1, pad);
    }
    const iv full = jb >= ja;
    const int k = -RED(ADD, full);
    int lo_min = RED(min, select((iv)limit, ja, full));
    const int lo_max_j = RED(max, select((iv)-1, ja, full));
    const int hi_min_j = RED(min, select((iv)limit, jb, full));
    const int hi_max_j = RED(max, select((iv)-1, jb, full));
    lo_min /= SS;
    const int lo_max = (lo_max_j + SS - 1) / SS;  // ceil; lo_max_j >= -1
    const int hi_min = (hi_min_j + 1) / SS;
    const int end = k > 0 ? hi_max_j / SS + 1 : lo_min;
    const int has_core = k > 0 && lo_max < hi_min;
    const int core_lit = has_core && (double)(SS * k) * scale >= 0.5;
    const int left_end = has_core ? lo_max : end;

    const long map_row = MAP_ROWS == 1 ? 0 : row;
    global const MAP_T *w_row = weights + (map_row * DMD_COLS + cols0[i]) * N_MAPS;
    if (core_lit) {
        global const MAP_T *c = prefix + (map_row * (DMD_COLS + 1) + cols0[i]) * N_MAPS;
        for (int p = 0; p < N_MAPS; ++p)
            acc[p] += (long)c[hi_min * N_MAPS + p] - (long)c[lo_max * N_MAPS + p];
        *first = min(*first, lo_max);
        *last = max(*last, hi_min);
    }
    // the edge mirrors: [lo_min, left_end) and, beside a core, [hi_min, end)
    for (int side = 0; side < 2; ++side) {
        int c0 = side ? hi_min : lo_min;
        int c1 = side ? (has_core ? end : hi_min) : (k > 0 ? left_end : lo_min);
        for (int col = c0; col < c1; ++col) {
            const int lo_j = col * SS, hi_j = col * SS + (SS - 1);
            const int count = RED(ADD, max(min(jb, (iv)hi_j) - max(ja, (iv)lo_j) + 1, 0));
            if ((double)count * scale >= 0.5) {
                for (int p = 0; p < N_MAPS; ++p)
                    acc[p] += w_row[col * N_MAPS + p];
                *first = min(*first, col);
                *last = max(*last, col + 1);
            }
        }
    }
}

// One work item per frame: Σ W over its lit mirrors, and the box rows and columns they take.
// With TRUTH, the maps are 1, 3x, 9x² (the same on every row) and the frame's sums are six:
// Σ 1, Σ 3x, Σ 9x², Σ 3y, Σ 9y², Σ 9xy, each row's first two weighted by its 3y.
kernel void frame_sums(
    const int n,
    FRAME_ARGS,
    global const int *reach,       // (n, 2) the box rows the object can reach: the others are dark
    global long *sums,             // (n, N_OUT) out
    global int *box)               // (n, 4) out: lit box rows [first, end), columns [first, end)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    long acc[N_OUT];
    for (int p = 0; p < N_OUT; ++p) acc[p] = 0;
    int row_first = BIG, row_end = -1, first = BIG, last = -1;
    for (int r = reach[2 * i]; r < reach[2 * i + 1]; ++r) {
        int row_lo = BIG, row_hi = -1;
#if TRUTH
        long row_acc[N_MAPS];
        for (int p = 0; p < N_MAPS; ++p) row_acc[p] = 0;
#else
        long *row_acc = acc;
#endif
        row_sums(i, r, FRAME_ARG_NAMES, row_acc, &row_lo, &row_hi);
#if TRUTH
        const long y3 = SUPER * GRID_N + 1 - (rows0[i] + r - ROW0);
        acc[0] += row_acc[0];
        acc[1] += row_acc[1];
        acc[2] += row_acc[2];
        acc[3] += row_acc[0] * y3;
        acc[4] += row_acc[0] * y3 * y3;
        acc[5] += row_acc[1] * y3;
#endif
        if (row_hi >= 0) {
            row_first = min(row_first, r);
            row_end = r + 1;
            first = min(first, row_lo);
            last = max(last, row_hi);
        }
    }
    for (int p = 0; p < N_OUT; ++p) sums[(long)i * N_OUT + p] = acc[p];
    box[4 * i] = row_first;
    box[4 * i + 1] = row_end;
    box[4 * i + 2] = first;
    box[4 * i + 3] = last;
}
