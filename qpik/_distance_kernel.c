/*
 * qpik._distance_kernel: the analytic distances of robot link segments to spheres and circles, and their rows
 * nᵀJ_p, from the kinematics Pinocchio computed (qpik/constraints/damper.py's round-obstacle pairs in C); the
 * support points a body holds against a flat face (qpik/support.py).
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

static PyMethodDef methods[] = {
    {"segment_pairs", (PyCFunction)(void (*)(void))segment_pairs, METH_FASTCALL,
     "segment_pairs(frames, Jt, consts, support, d, normal, rows, points) -> min d: segment × sphere/circle "
     "distances, normals, rows nᵀJ_p and witness points into the given arrays."},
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
    if (mod != NULL && PyModule_AddIntConstant(mod, "LAYOUT", 2) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
