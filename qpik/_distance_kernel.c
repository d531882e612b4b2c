/*
 * qpik._distance_kernel: the analytic distances of robot link segments to spheres and circles, and their rows
 * nᵀJ_p, from the kinematics Pinocchio computed (qpik/constraints/damper.py's round-obstacle pairs in C); the
 * support points a body holds against a flat face (qpik/support.py); the broad phase's capsule gaps
 * (qpik/broadphase.py); the dampers' h and G from their distances and rows.
 *
 * For segment k (points a + s u, s in [0, 1], fixed to joint j_k: a = R_j a_l + t_j, u = R_j u_l) and obstacle o
 * (centre c, radius r, metric M = diag(1, 1, m_z): m_z = 1 for a sphere, 0 for a circle, an infinite z-cylinder):
 *
 *     s = clip(−(M(a − c))·(M u) / ‖M u‖², 0, 1),  p = a + s u,  ρ = ‖M(p − c)‖,  n = M(p − c)/ρ,  d = ρ − r,
 *     row_i = (n·v_i + (p × n)·ω_i) · support_k,i        (v_i, ω_i: column i of the world Jacobian data.J)
 *
 * Pairs are obstacle-major (pair o·K + k), as qpik.distances.DistanceModel names them. The inputs are read in
 * place through the buffer protocol: the joint placements as one (njoints, 12) array (each: R column-major, then
 * t, Pinocchio's SE3 layout), the Jacobian's columns as an (nv, 6) array (data.J transposed, a view).
 */
#include "_kernel_buffers.h"
#include <math.h>

#define EPS 1e-12

static double clamp01(double x) { return x < 0.0 ? 0.0 : (x > 1.0 ? 1.0 : x); }
#define TIE 1e-7 /* [m]: support points this close in height are equally low (qpik/support.py) */

/*
 * segment_pairs(frames, Jt, consts, support, d, normal, rows, points) -> min d (inf without pairs)
 * consts = [K, O, then per segment (joint, a_l (3), u_l (3)), then per obstacle (c (3), r, m_z)];
 * support (K, nv) of 0/1; d (P,), normal (P, 3), rows (P, nv), points (P, 3) are written, P = O·K.
 */
static PyObject *segment_pairs(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 8, "segment_pairs(frames, Jt, consts, support, d, normal, rows, points)") < 0) return NULL;
    Buf bufs[8], *const bf = bufs, *const bJ = bufs + 1, *const bc = bufs + 2, *const bs = bufs + 3,
                 *const bd = bufs + 4, *const bn = bufs + 5, *const br = bufs + 6, *const bp = bufs + 7;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    if (get_buf(args[0], bf, 0, 0, 12, "frames") < 0 || get_buf(args[1], bJ, 0, 0, 6, "Jt") < 0 ||
        get_buf(args[2], bc, 0, 0, 2, "consts") < 0 || get_buf(args[3], bs, 0, 0, 0, "support") < 0 ||
        get_buf(args[4], bd, 1, 0, 0, "d") < 0 || get_buf(args[5], bn, 1, 0, 0, "normal") < 0 ||
        get_buf(args[6], br, 1, 0, 0, "rows") < 0 || get_buf(args[7], bp, 1, 0, 0, "points") < 0)
        goto done;
    const double *cs = bc->p;
    const Py_ssize_t K = (Py_ssize_t)cs[0], O = (Py_ssize_t)cs[1], P = K * O, nv = bJ->len / 6;
    const Py_ssize_t njoints = bf->len / 12;
    if ((bc->len != 2 + 7 * K + 5 * O && size_error("consts", bc->len, 2 + 7 * K + 5 * O) < 0) ||
        (bJ->len != 6 * nv && size_error("Jt", bJ->len, 6 * nv) < 0) ||
        (bs->len != K * nv && size_error("support", bs->len, K * nv) < 0) || (bd->len != P && size_error("d", bd->len, P) < 0) ||
        (bn->len != 3 * P && size_error("normal", bn->len, 3 * P) < 0) ||
        (br->len != P * nv && size_error("rows", br->len, P * nv) < 0) ||
        (bp->len != 3 * P && size_error("points", bp->len, 3 * P) < 0))
        goto done;
    const double *seg = cs + 2, *obs = cs + 2 + 7 * K, *J = bJ->p;
    double dmin = INFINITY;
    for (Py_ssize_t k = 0; k < K; k++) {
        const double *sk = seg + 7 * k;
        const Py_ssize_t j = (Py_ssize_t)sk[0];
        if (j < 0 || j >= njoints) {
            PyErr_Format(PyExc_ValueError, "segment %zd is on joint %zd, the frames hold %zd", k, j, njoints);
            goto done;
        }
        const double *F = bf->p + 12 * j; /* R column-major: R[r][c] = F[3c + r]; t = F[9..11] */
        double a[3], u[3];
        for (int r = 0; r < 3; r++) {
            a[r] = F[9 + r] + F[r] * sk[1] + F[3 + r] * sk[2] + F[6 + r] * sk[3];
            u[r] = F[r] * sk[4] + F[3 + r] * sk[5] + F[6 + r] * sk[6];
        }
        for (Py_ssize_t o = 0; o < O; o++) {
            const double *ob = obs + 5 * o, mz = ob[4];
            const Py_ssize_t i = o * K + k;
            const double um[3] = {u[0], u[1], u[2] * mz};
            const double w0[3] = {a[0] - ob[0], a[1] - ob[1], (a[2] - ob[2]) * mz};
            double den = um[0] * um[0] + um[1] * um[1] + um[2] * um[2];
            if (den < EPS) den = EPS;
            double s = -(w0[0] * um[0] + w0[1] * um[1] + w0[2] * um[2]) / den;
            s = s < 0.0 ? 0.0 : (s > 1.0 ? 1.0 : s);
            const double diff[3] = {w0[0] + s * um[0], w0[1] + s * um[1], w0[2] + s * um[2]};
            const double rho = sqrt(diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2]);
            const double inv = 1.0 / (rho > EPS ? rho : EPS);
            double *n = bn->p + 3 * i, *p = bp->p + 3 * i, *row = br->p + nv * i;
            for (int r = 0; r < 3; r++) {
                n[r] = diff[r] * inv;
                p[r] = a[r] + s * u[r];
            }
            const double pxn[3] = {p[1] * n[2] - p[2] * n[1], p[2] * n[0] - p[0] * n[2], p[0] * n[1] - p[1] * n[0]};
            const double *sup = bs->p + nv * k;
            for (Py_ssize_t c = 0; c < nv; c++) {
                const double *col = J + 6 * c;
                row[c] = sup[c] * (n[0] * col[0] + n[1] * col[1] + n[2] * col[2] + pxn[0] * col[3] + pxn[1] * col[4] +
                                   pxn[2] * col[5]);
            }
            const double d = rho - ob[3];
            bd->p[i] = d;
            if (d < dmin) dmin = d;
        }
    }
    result = PyFloat_FromDouble(dmin);
done:
    release_all(bufs, 8);
    return result;
}

/*
 * support_select(frames, consts, points, bodies, normals, p_obstacle, cutoff, heights, out) -> None
 * The support points of qpik/support.py: for pair a (its body b, unit normal n, obstacle witness p_O), every point
 * (v, r) of b, fixed to joint j_b (x = R_j v + t_j), has the height h = nᵀ(x − p_O) − r above the contact plane;
 * the K lowest below ``cutoff`` and within ``band`` of the lowest, at least ``spacing`` apart (in the body's frame),
 * are written lowest first (of
 * points within TIE of the lowest height, the first one: structural ties, a symmetric hull's vertices, do not
 * reorder with rounding):
 * heights (A, K) (+inf where fewer are held) and their surface points x − r n in the world, out (A, K, 3).
 * consts = [B, K, spacing, band, then per body (joint, offset, count)]; points (V, 4) = (x, y, z, r) per point.
 */
static PyObject *support_select(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 9, "support_select(frames, consts, points, bodies, normals, p_obstacle, cutoff, heights, out)") <
        0)
        return NULL;
    Buf bufs[8], *const bf = bufs, *const bc = bufs + 1, *const bp = bufs + 2, *const bb = bufs + 3,
                 *const bn = bufs + 4, *const bo = bufs + 5, *const bh = bufs + 6, *const bx = bufs + 7;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    double *h = NULL;
    Py_ssize_t *cand = NULL;
    const double cutoff = PyFloat_AsDouble(args[6]);
    if (cutoff == -1.0 && PyErr_Occurred()) return NULL;
    if (get_buf(args[0], bf, 0, 0, 12, "frames") < 0 || get_buf(args[1], bc, 0, 0, 4, "consts") < 0 ||
        get_buf(args[2], bp, 0, 0, 0, "points") < 0 || get_buf(args[3], bb, 0, 0, 0, "bodies") < 0 ||
        get_buf(args[4], bn, 0, 0, 0, "normals") < 0 || get_buf(args[5], bo, 0, 0, 0, "p_obstacle") < 0 ||
        get_buf(args[7], bh, 1, 0, 0, "heights") < 0 || get_buf(args[8], bx, 1, 0, 0, "out") < 0)
        goto done;
    const double *cs = bc->p;
    const Py_ssize_t B = (Py_ssize_t)cs[0], K = (Py_ssize_t)cs[1], A = bb->len, V = bp->len / 4;
    const Py_ssize_t njoints = bf->len / 12;
    const double spacing2 = cs[2] * cs[2], band = cs[3];
    if ((bc->len != 4 + 3 * B && size_error("consts", bc->len, 4 + 3 * B) < 0) ||
        (bn->len != 3 * A && size_error("normals", bn->len, 3 * A) < 0) ||
        (bo->len != 3 * A && size_error("p_obstacle", bo->len, 3 * A) < 0) ||
        (bh->len != K * A && size_error("heights", bh->len, K * A) < 0) ||
        (bx->len != 3 * K * A && size_error("out", bx->len, 3 * K * A) < 0))
        goto done;
    Py_ssize_t most = 1;
    for (Py_ssize_t b = 0; b < B; b++) {
        const double *cb = cs + 4 + 3 * b;
        const Py_ssize_t j = (Py_ssize_t)cb[0], o = (Py_ssize_t)cb[1], m = (Py_ssize_t)cb[2];
        if (j < 0 || j >= njoints || o < 0 || m < 0 || o + m > V) {
            PyErr_Format(PyExc_ValueError, "body %zd: joint %zd or points [%zd, %zd) out of range", b, j, o, o + m);
            goto done;
        }
        if (m > most) most = m;
    }
    h = PyMem_Malloc(sizeof(double) * (size_t)most);
    cand = PyMem_Malloc(sizeof(Py_ssize_t) * (size_t)most);
    if (h == NULL || cand == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t a = 0; a < A; a++) {
        const Py_ssize_t b = (Py_ssize_t)bb->p[a];
        if (b < 0 || b >= B) {
            PyErr_Format(PyExc_ValueError, "pair %zd names body %zd of %zd", a, b, B);
            goto done;
        }
        const double *cb = cs + 4 + 3 * b, *n = bn->p + 3 * a, *pO = bo->p + 3 * a;
        const Py_ssize_t o = (Py_ssize_t)cb[1], m = (Py_ssize_t)cb[2];
        const double *F = bf->p + 12 * (Py_ssize_t)cb[0]; /* R[r][c] = F[3c + r]; t = F[9..11] */
        double nl[3], base = 0.0;                           /* n in the joint frame: Rᵀn; base = nᵀ(t − p_O) */
        for (int c = 0; c < 3; c++) nl[c] = F[3 * c] * n[0] + F[3 * c + 1] * n[1] + F[3 * c + 2] * n[2];
        for (int r = 0; r < 3; r++) base += n[r] * (F[9 + r] - pO[r]);
        const double *pts = bp->p + 4 * o;
        double lowest = INFINITY;
        for (Py_ssize_t i = 0; i < m; i++) {
            const double *v = pts + 4 * i;
            h[i] = v[0] * nl[0] + v[1] * nl[1] + v[2] * nl[2] + base - v[3];
            if (h[i] < lowest) lowest = h[i];
        }
        const double top = lowest + band < cutoff ? lowest + band : cutoff;
        Py_ssize_t c = 0; /* the candidates: below the band's top, in the body's order */
        for (Py_ssize_t i = 0; i < m; i++)
            if (h[i] < top) cand[c++] = i;
        double *ha = bh->p + K * a, *xa = bx->p + 3 * K * a;
        for (Py_ssize_t k = 0; k < K; k++) {
            Py_ssize_t best = -1; /* an index into cand */
            for (Py_ssize_t j = 0; j < c; j++)
                if (best < 0 || h[cand[j]] < h[cand[best]]) best = j;
            if (best >= 0) { /* ties within TIE go to the first point: rounding does not reorder them */
                const double tie = h[cand[best]] + TIE;
                for (Py_ssize_t j = 0; j < best; j++)
                    if (h[cand[j]] <= tie) {
                        best = j;
                        break;
                    }
            }
            if (best < 0) {
                for (; k < K; k++) {
                    ha[k] = INFINITY;
                    xa[3 * k] = xa[3 * k + 1] = xa[3 * k + 2] = 0.0;
                }
                break;
            }
            const Py_ssize_t i = cand[best];
            const double *v = pts + 4 * i;
            ha[k] = h[i];
            for (int r = 0; r < 3; r++)
                xa[3 * k + r] = F[r] * v[0] + F[3 + r] * v[1] + F[6 + r] * v[2] + F[9 + r] - v[3] * n[r];
            Py_ssize_t kept = 0; /* drop the chosen point and those within the spacing of it */
            for (Py_ssize_t j = 0; j < c; j++) {
                const double *w = pts + 4 * cand[j];
                const double dx = w[0] - v[0], dy = w[1] - v[1], dz = w[2] - v[2];
                if (cand[j] != i && dx * dx + dy * dy + dz * dz >= spacing2) cand[kept++] = cand[j];
            }
            c = kept;
        }
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyMem_Free(h);
    PyMem_Free(cand);
    release_all(bufs, 8);
    return result;
}

/* The distance between the segments p1–q1 and p2–q2 (either possibly a point): Ericson, Real-Time Collision
   Detection §5.1.9, as qpik/broadphase.py's segment_distances. */
static double segment_distance(const double *p1, const double *q1, const double *p2, const double *q2) {
    double d1[3], d2[3], w[3];
    for (int r = 0; r < 3; r++) {
        d1[r] = q1[r] - p1[r];
        d2[r] = q2[r] - p2[r];
        w[r] = p1[r] - p2[r];
    }
    const double a = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2], e = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2];
    const double f = d2[0] * w[0] + d2[1] * w[1] + d2[2] * w[2], c = d1[0] * w[0] + d1[1] * w[1] + d1[2] * w[2];
    const double b = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2];
    const int point1 = a <= EPS, point2 = e <= EPS;
    const double a_ = point1 ? 1.0 : a, e_ = point2 ? 1.0 : e;
    double s, t;
    if (point1 && point2) {
        s = t = 0.0;
    } else if (point1) {
        s = 0.0;
        t = clamp01(f / e_);
    } else if (point2) {
        t = 0.0;
        s = clamp01(-c / a_);
    } else {
        const double denom = a * e - b * b;
        s = denom > 1e-12 * a * e ? clamp01((b * f - c * e) / denom) : 0.0;
        t = (b * s + f) / e_;
        if (t < 0.0) {
            s = clamp01(-c / a_);
            t = 0.0;
        } else if (t > 1.0) {
            s = clamp01((b - c) / a_);
            t = 1.0;
        }
    }
    double dd = 0.0;
    for (int r = 0; r < 3; r++) {
        const double x = (p1[r] + d1[r] * s) - (p2[r] + d2[r] * t);
        dd += x * x;
    }
    return sqrt(dd);
}

/* W = (a, b, centre, radius): the sphere about the segment's midpoint that holds the capsule (none for a half-space:
   radius −inf, so that no test against it rejects). */
static void bound_sphere(double *W, double r, int kind) {
    double h = 0.0;
    for (int c = 0; c < 3; c++) {
        W[6 + c] = 0.5 * (W[c] + W[3 + c]);
        h += (W[3 + c] - W[c]) * (W[3 + c] - W[c]);
    }
    W[9] = kind == 1 ? -INFINITY : 0.5 * sqrt(h) + r;
}

/*
 * capsule_gaps(frames, table, pairs, cutoff, out, near) -> the number of pairs within the cut-off
 * qpik/broadphase.py: per capsule (table (C, 9)): kind (0 capsule, 1 half-space: a = n, b[0] = offset, 2 a capsule
 * measured in the xy-plane), frame (a joint, or -1: the world), a (3), b (3), r; per pair (pairs (P, 2), the first a
 * capsule): out = ‖c_A − c_B‖ − r_A − r_B, or for a half-space min(nᵀa, nᵀb) − offset − r_A [m]; a pair whose
 * capsules' bounding spheres are ``cutoff`` or more apart gets ``cutoff`` (a lower bound too), without the segments,
 * and so does every pair of a world capsule (an obstacle) whose sphere is that far from the sphere holding every
 * moving capsule (the robot). ``near`` (P,) (or None) receives the indices of the pairs whose gap is below ``cutoff``.
 */
static PyObject *capsule_gaps(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 6, "capsule_gaps(frames, table, pairs, cutoff, out, near)") < 0) return NULL;
    const double cutoff = PyFloat_AsDouble(args[3]);
    if (cutoff == -1.0 && PyErr_Occurred()) return NULL;
    Buf bufs[5], *const bf = bufs, *const bt = bufs + 1, *const bp = bufs + 2, *const bo = bufs + 3,
                 *const bn = bufs + 4;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    double *world = NULL;
    char *far = NULL;
    if (get_buf(args[0], bf, 0, 0, 0, "frames") < 0 || get_buf(args[1], bt, 0, 0, 0, "table") < 0 ||
        get_buf(args[2], bp, 0, 0, 0, "pairs") < 0 || get_buf(args[4], bo, 1, 0, 0, "out") < 0 ||
        get_buf(args[5], bn, 1, 1, 0, "near") < 0)
        goto done;
    const Py_ssize_t C = bt->len / 9, P = bp->len / 2, njoints = bf->len / 12;
    if (bn->held && bn->len != P && size_error("near", bn->len, P) < 0) goto done;
    if ((bt->len != 9 * C && size_error("table", bt->len, 9 * C) < 0) ||
        (bp->len != 2 * P && size_error("pairs", bp->len, 2 * P) < 0) || (bo->len != P && size_error("out", bo->len, P) < 0))
        goto done;
    world = PyMem_Malloc(sizeof(double) * 10 * (size_t)(C > 0 ? C : 1));
    far = PyMem_Malloc((size_t)(C > 0 ? C : 1));
    if (world == NULL || far == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t k = 0; k < C; k++) { /* the segment ends in the world, and the capsule's bounding sphere */
        const double *T = bt->p + 9 * k;
        const Py_ssize_t frame = (Py_ssize_t)T[1];
        double *W = world + 10 * k;
        if (frame < 0 || (int)T[0] == 1) {
            memcpy(W, T + 2, 6 * sizeof(double));
            bound_sphere(W, T[8], (int)T[0]);
            continue;
        }
        if (frame >= njoints) {
            PyErr_Format(PyExc_ValueError, "capsule %zd is on joint %zd, the frames hold %zd", k, frame, njoints);
            goto done;
        }
        const double *F = bf->p + 12 * frame; /* R[r][c] = F[3c + r]; t = F[9..11] */
        for (int r = 0; r < 3; r++) {
            W[r] = F[9 + r] + F[r] * T[2] + F[3 + r] * T[3] + F[6 + r] * T[4];
            W[3 + r] = F[9 + r] + F[r] * T[5] + F[3 + r] * T[6] + F[6 + r] * T[7];
        }
        bound_sphere(W, T[8], 0);
    }
    /* the sphere about the moving capsules' centres that holds them all (the robot): a capsule in the world whose
       sphere is the cut-off or more away from it is far from every body (far[k] = 1), tested once */
    double centre[3] = {0.0, 0.0, 0.0}, reach = 0.0;
    Py_ssize_t moving = 0;
    for (Py_ssize_t k = 0; k < C; k++)
        if (bt->p[9 * k + 1] >= 0.0) {
            for (int r = 0; r < 3; r++) centre[r] += world[10 * k + 6 + r];
            moving++;
        }
    for (int r = 0; r < 3; r++) centre[r] /= moving ? (double)moving : 1.0;
    for (Py_ssize_t k = 0; k < C; k++)
        if (bt->p[9 * k + 1] >= 0.0) {
            const double *W = world + 10 * k;
            const double dx = W[6] - centre[0], dy = W[7] - centre[1], dz = W[8] - centre[2];
            const double out = sqrt(dx * dx + dy * dy + dz * dz) + W[9];
            if (out > reach) reach = out;
        }
    for (Py_ssize_t k = 0; k < C; k++) {
        far[k] = 0;
        const double *W = world + 10 * k;
        const int kind = (int)bt->p[9 * k];
        if (!moving || bt->p[9 * k + 1] >= 0.0 || kind == 1) continue;
        const double dx = W[6] - centre[0], dy = W[7] - centre[1], dz = kind == 2 ? 0.0 : W[8] - centre[2];
        const double total = reach + W[9] + cutoff;
        far[k] = total > 0.0 && kind != 2 && dx * dx + dy * dy + dz * dz >= total * total;
    }
    for (Py_ssize_t k = 0; k < P; k++) {
        const Py_ssize_t i = (Py_ssize_t)bp->p[2 * k], j = (Py_ssize_t)bp->p[2 * k + 1];
        if (i < 0 || i >= C || j < 0 || j >= C) {
            PyErr_Format(PyExc_ValueError, "pair %zd names capsules %zd and %zd of %zd", k, i, j, C);
            goto done;
        }
        if (far[j]) {
            bo->p[k] = cutoff;
            continue;
        }
        const double *A = world + 10 * i, *B = world + 10 * j, ri = bt->p[9 * i + 8], rj = bt->p[9 * j + 8];
        const int kind = (int)bt->p[9 * j];
        if (kind != 1) { /* the bounding spheres apart by the cut-off or more: the cut-off is a lower bound */
            const double dx = A[6] - B[6], dy = A[7] - B[7], dz = kind == 2 ? 0.0 : A[8] - B[8];
            const double reach = A[9] + B[9] + cutoff;
            if (reach > 0.0 && dx * dx + dy * dy + dz * dz >= reach * reach) {
                bo->p[k] = cutoff;
                continue;
            }
        }
        if (kind == 1) {
            const double ha = A[0] * B[0] + A[1] * B[1] + A[2] * B[2], hb = A[3] * B[0] + A[4] * B[1] + A[5] * B[2];
            bo->p[k] = (ha < hb ? ha : hb) - B[3] - ri;
        } else if (kind == 2) {
            const double p1[3] = {A[0], A[1], 0.0}, q1[3] = {A[3], A[4], 0.0}, p2[3] = {B[0], B[1], 0.0},
                         q2[3] = {B[3], B[4], 0.0};
            bo->p[k] = segment_distance(p1, q1, p2, q2) - ri - rj;
        } else {
            bo->p[k] = segment_distance(A, A + 3, B, B + 3) - ri - rj;
        }
    }
    Py_ssize_t count = 0; /* the pairs within the cut-off, in order */
    if (bn->held)
        for (Py_ssize_t k = 0; k < P; k++)
            if (bo->p[k] < cutoff) bn->p[count++] = (double)k;
    result = PyLong_FromSsize_t(count);
done:
    PyMem_Free(world);
    PyMem_Free(far);
    release_all(bufs, 5);
    return result;
}

/*
 * pair_rows(Jt, support, joint_a, joint_b, d, normal, p, at, clear, normalise, d_out, n_out, rows_out) -> zero
 * The damper rows of measured pairs (qpik/collision.py): for pair k (bodies on joints joint_a[k] and joint_b[k],
 * -1 for an obstacle; distance d[k], unit normal n towards A, witness point p on A), the row
 *     nᵀ(J_A(p) − J_B(p − d n)) = Σ_c sup_A,c (n·v_c + (p × n)·ω_c) − sup_B,c (n·v_c + ((p − d n) × n)·ω_c)
 * = Σ_c (sup_A,c − sup_B,c)(n·v_c + (p × n)·ω_c), since (p − d n) × n = p × n: the columns that move both bodies
 * cancel (v_c, ω_c: column c of the world Jacobian, Jt (nv, 6); support (njoints, nv) of 0/1), written to row at[k] of
 * rows_out (R, nv), with d and n to d_out (R,) and n_out (R, 3), after the rows ``clear`` were reset (d = +inf,
 * zero row). With ``normalise``, normal holds coal's normal (A → other) and is turned into the unit normal towards A
 * in place; a pair whose normal is zero is then left unwritten and counted (the return value): the caller gives it
 * a direction and calls again without ``normalise``.
 */
static PyObject *pair_rows(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 13,
                    "pair_rows(Jt, support, joint_a, joint_b, d, normal, p, at, clear, normalise, d_out, n_out, "
                    "rows_out)") < 0)
        return NULL;
    Buf bufs[12], *const bJ = bufs, *const bs = bufs + 1, *const ba = bufs + 2, *const bb = bufs + 3,
                  *const bd = bufs + 4, *const bn = bufs + 5, *const bp = bufs + 6, *const bat = bufs + 7,
                  *const bc = bufs + 8, *const bdo = bufs + 9, *const bno = bufs + 10, *const bro = bufs + 11;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    const int normalise = PyObject_IsTrue(args[9]);
    if (normalise < 0) return NULL;
    if (get_buf(args[0], bJ, 0, 0, 6, "Jt") < 0 || get_buf(args[1], bs, 0, 0, 0, "support") < 0 ||
        get_buf(args[2], ba, 0, 0, 0, "joint_a") < 0 || get_buf(args[3], bb, 0, 0, 0, "joint_b") < 0 ||
        get_buf(args[4], bd, 0, 0, 0, "d") < 0 || get_buf(args[5], bn, 1, 0, 0, "normal") < 0 ||
        get_buf(args[6], bp, 0, 0, 0, "p") < 0 || get_buf(args[7], bat, 0, 0, 0, "at") < 0 ||
        get_buf(args[8], bc, 0, 0, 0, "clear") < 0 || get_buf(args[10], bdo, 1, 0, 0, "d_out") < 0 ||
        get_buf(args[11], bno, 1, 0, 0, "n_out") < 0 || get_buf(args[12], bro, 1, 0, 0, "rows_out") < 0)
        goto done;
    const Py_ssize_t nv = bJ->len / 6, K = bd->len, R = bdo->len, njoints = nv ? bs->len / nv : 0;
    if ((bJ->len != 6 * nv && size_error("Jt", bJ->len, 6 * nv) < 0) ||
        (bs->len != njoints * nv && size_error("support", bs->len, njoints * nv) < 0) ||
        (ba->len != K && size_error("joint_a", ba->len, K) < 0) || (bb->len != K && size_error("joint_b", bb->len, K) < 0) ||
        (bn->len != 3 * K && size_error("normal", bn->len, 3 * K) < 0) ||
        (bp->len != 3 * K && size_error("p", bp->len, 3 * K) < 0) || (bat->len != K && size_error("at", bat->len, K) < 0) ||
        (bno->len != 3 * R && size_error("n_out", bno->len, 3 * R) < 0) ||
        (bro->len != R * nv && size_error("rows_out", bro->len, R * nv) < 0))
        goto done;
    for (Py_ssize_t c = 0; c < bc->len; c++) {
        const Py_ssize_t r = (Py_ssize_t)bc->p[c];
        if (r < 0 || r >= R) {
            PyErr_Format(PyExc_ValueError, "row %zd to clear, of %zd", r, R);
            goto done;
        }
        bdo->p[r] = INFINITY;
        memset(bro->p + r * nv, 0, sizeof(double) * (size_t)nv);
    }
    long zero = 0;
    const double *J = bJ->p;
    for (Py_ssize_t k = 0; k < K; k++) {
        double *n = bn->p + 3 * k;
        if (normalise) {
            const double norm = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
            if (!(norm > 1e-9)) {
                zero++;
                continue;
            }
            for (int r = 0; r < 3; r++) n[r] /= -norm;
        }
        const Py_ssize_t ja = (Py_ssize_t)ba->p[k], jb = (Py_ssize_t)bb->p[k], r = (Py_ssize_t)bat->p[k];
        if (ja < 0 || ja >= njoints || jb >= njoints || r < 0 || r >= R) {
            PyErr_Format(PyExc_ValueError, "pair %zd: joints %zd, %zd of %zd, row %zd of %zd", k, ja, jb, njoints, r, R);
            goto done;
        }
        const double *p = bp->p + 3 * k;
        const double pxn[3] = {p[1] * n[2] - p[2] * n[1], p[2] * n[0] - p[0] * n[2], p[0] * n[1] - p[1] * n[0]};
        const double *sa = bs->p + nv * ja, *sb = jb >= 0 ? bs->p + nv * jb : NULL;
        double *row = bro->p + nv * r;
        for (Py_ssize_t c = 0; c < nv; c++) {
            const double *col = J + 6 * c;
            const double w = sb != NULL ? sa[c] - sb[c] : sa[c];
            row[c] = w == 0.0 ? 0.0
                              : w * (n[0] * col[0] + n[1] * col[1] + n[2] * col[2] + pxn[0] * col[3] + pxn[1] * col[4] +
                                     pxn[2] * col[5]);
        }
        bdo->p[r] = bd->p[k];
        for (int c = 0; c < 3; c++) bno->p[3 * r + c] = n[c];
    }
    result = PyLong_FromLong(zero);
done:
    release_all(bufs, 12);
    return result;
}

/*
 * damper_rows(d, rows, gain, d_s, d_infl, h, G) -> None
 * The velocity dampers' rows (qpik/constraints/damper.py) in one pass: h_i = gain_i (d_i − d_s,i), +inf where
 * d_i >= d_infl (a NaN d stays NaN), and G = −rows; d, gain, d_s, h (R,), rows and G (R, nv).
 */
static PyObject *damper_rows(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 7, "damper_rows(d, rows, gain, d_s, d_infl, h, G)") < 0) return NULL;
    Buf bufs[6], *const bd = bufs, *const br = bufs + 1, *const bg = bufs + 2, *const bs = bufs + 3,
                 *const bh = bufs + 4, *const bG = bufs + 5;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    const double d_infl = PyFloat_AsDouble(args[4]);
    if (d_infl == -1.0 && PyErr_Occurred()) return NULL;
    if (get_buf(args[0], bd, 0, 0, 0, "d") < 0 || get_buf(args[1], br, 0, 0, 0, "rows") < 0 ||
        get_buf(args[2], bg, 0, 0, 0, "gain") < 0 || get_buf(args[3], bs, 0, 0, 0, "d_s") < 0 ||
        get_buf(args[5], bh, 1, 0, 0, "h") < 0 || get_buf(args[6], bG, 1, 0, 0, "G") < 0)
        goto done;
    const Py_ssize_t R = bd->len;
    if ((bg->len != R && size_error("gain", bg->len, R) < 0) || (bs->len != R && size_error("d_s", bs->len, R) < 0) ||
        (bh->len != R && size_error("h", bh->len, R) < 0) || (bG->len != br->len && size_error("G", bG->len, br->len) < 0) ||
        (R && br->len % R != 0 && size_error("rows", br->len, R) < 0))
        goto done;
    for (Py_ssize_t i = 0; i < R; i++) {
        const double d = bd->p[i];
        bh->p[i] = d >= d_infl ? INFINITY : bg->p[i] * (d - bs->p[i]);
    }
    for (Py_ssize_t i = 0; i < br->len; i++) bG->p[i] = -br->p[i];
    Py_INCREF(Py_None);
    result = Py_None;
done:
    release_all(bufs, 6);
    return result;
}

static PyMethodDef methods[] = {
    {"segment_pairs", (PyCFunction)(void (*)(void))segment_pairs, METH_FASTCALL,
     "segment_pairs(frames, Jt, consts, support, d, normal, rows, points) -> min d: segment × sphere/circle "
     "distances, normals, rows nᵀJ_p and witness points into the given arrays."},
    {"capsule_gaps", (PyCFunction)(void (*)(void))capsule_gaps, METH_FASTCALL,
     "capsule_gaps(frames, table, pairs, cutoff, out, near) -> count: every pair's bounding-capsule gap, a lower bound of "
     "its distance, and the pairs below the cut-off "
     "(qpik/broadphase.py)."},
    {"damper_rows", (PyCFunction)(void (*)(void))damper_rows, METH_FASTCALL,
     "damper_rows(d, rows, gain, d_s, d_infl, h, G): h = gain (d − d_s), +inf where d >= d_infl, and G = −rows "
     "(qpik/constraints/damper.py)."},
    {"pair_rows", (PyCFunction)(void (*)(void))pair_rows, METH_FASTCALL,
     "pair_rows(Jt, support, joint_a, joint_b, d, normal, p, at, clear, normalise, d_out, n_out, rows_out) -> zero "
     "normals: the damper rows of measured pairs written at their rows (qpik/collision.py)."},
    {"support_select", (PyCFunction)(void (*)(void))support_select, METH_FASTCALL,
     "support_select(frames, consts, points, bodies, normals, p_obstacle, cutoff, heights, out): the K lowest "
     "support points of each pair's body along its normal, at least the spacing apart (qpik/support.py)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_distance_kernel",
                                    "Compiled segment × sphere/circle distances (see qpik/constraints/damper.py).",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

/* LAYOUT: the version of the functions above; qpik.kernels uses the kernel only when it knows it. */
PyMODINIT_FUNC PyInit__distance_kernel(void) {
    PyObject *mod = PyModule_Create(&module);
    if (mod != NULL && PyModule_AddIntConstant(mod, "LAYOUT", 4) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
