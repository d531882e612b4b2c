/*
 * qpik._planar_kernel: the per-sample terms of qpik.planar (PlanarQP.evaluate, PlanarGPM.gpm_step) in C.
 *
 * The maths, the packing of the constants and the layout of the outputs are those of qpik/planar.py,
 * which keeps the same computation in Python (the reference the tests compare this kernel with, to
 * rounding, and the path taken when this extension is not built). A point (x, y) of the plane is held
 * as two doubles; joint k (0-based) has world angle phi_k = sum_{i<=k} (beta_i + s_i q_i) and origin
 * o_k = o_{k-1} + R(phi_{k-1}) t_k.
 *
 * Both functions read and write caller-owned float64 buffers through the buffer protocol (no numpy C
 * API, nothing allocated per call except the returned float or tuple).
 */
#include "_kernel_buffers.h"
#include <math.h>

#define EPS 1e-12
#define MAX_JOINTS 64
#define OUTSIDE_TOL 1e-7

/* Header fields of a packed QP description (PlanarQP._pack). */
enum {
    QP_N, QP_NSEG, QP_NCIRC, QP_EE_JOINT, QP_EE_X, QP_EE_Y, QP_GAIN, QP_DS, QP_DINFL, QP_FF, QP_DT, QP_REG,
    QP_POSTURE, QP_HAS_QLIM, QP_HAS_VMAX, QP_HEADER
};
/* Header fields of a packed GPM description (PlanarGPM._pack). */
enum { GPM_N, GPM_NPTS, GPM_NCIRC, GPM_EE_JOINT, GPM_EE_X, GPM_EE_Y, GPM_ETA, GPM_RHO0, GPM_FLOOR, GPM_HEADER };

/* Joint origins (ox, oy) and rotations (ex, ey) = (cos phi_k, sin phi_k) at q; ``joint`` holds
   [beta, sign, tx, ty, ...] every ``stride`` values. */
static void frames(int n, const double *joint, int stride, const double *q, double *ox, double *oy, double *ex,
                   double *ey) {
    double x = 0.0, y = 0.0, cx = 1.0, cy = 0.0, phi = 0.0;
    for (int k = 0; k < n; k++) {
        const double *jk = joint + (size_t)k * stride;
        x += cx * jk[2] - cy * jk[3];
        y += cy * jk[2] + cx * jk[3];
        phi += jk[0] + jk[1] * q[k];
        cx = cos(phi);
        cy = sin(phi);
        ox[k] = x;
        oy[k] = y;
        ex[k] = cx;
        ey[k] = cy;
    }
}

/* World position of the point with local xy (lx, ly) on chain joint j (j < 0: fixed to the world). */
static void place(int j, double lx, double ly, const double *ox, const double *oy, const double *ex,
                  const double *ey, double *px, double *py) {
    if (j < 0) {
        *px = lx;
        *py = ly;
        return;
    }
    *px = ox[j] + ex[j] * lx - ey[j] * ly;
    *py = oy[j] + ey[j] * lx + ex[j] * ly;
}

/*
 * qp_terms(consts, q, target, out) -> min d (inf without pairs)
 *
 * consts: header (QP_*), then per joint [beta, sign, tx, ty, qmin, qmax, vmax*dt, q_ref] (8n), per segment
 * [joint, ax, ay, ux, uy, 1/|u|^2] (6 each), per circle [cx, cy, r, vx, vy] (5 each).
 * out: H (n*n), g (n), G (m*n), h (m), lower (n), upper (n), d (m), J (2n), e = x_ref - x (2), outside (1),
 * with m = segments * circles, obstacle-major.
 */
static PyObject *qp_terms(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 4, "qp_terms(consts, q, target, out)") < 0) return NULL;
    Buf bufs[4], *const bc = bufs, *const bq = bufs + 1, *const bt = bufs + 2, *const bo = bufs + 3;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    if (get_buf(args[0], bc, 0, 0, QP_HEADER, "consts") < 0) goto done;
    const double *c = (const double *)bc->view.buf;
    const int n = (int)c[QP_N], nseg = (int)c[QP_NSEG], ncirc = (int)c[QP_NCIRC];
    const int m = nseg * ncirc;
    if (n < 1 || n > MAX_JOINTS || nseg < 0 || ncirc < 0 ||
        bc->view.len / 8 < QP_HEADER + 8 * n + 6 * nseg + 5 * ncirc) {
        PyErr_SetString(PyExc_ValueError, "consts is not a packed planar QP description");
        goto done;
    }
    if (get_buf(args[1], bq, 0, 0, n, "q") < 0 || get_buf(args[2], bt, 0, 0, 2, "target") < 0 ||
        get_buf(args[3], bo, 1, 0, n * n + n + m * n + m + 2 * n + m + 2 * n + 3, "out") < 0)
        goto done;
    const double *q = (const double *)bq->view.buf, *target = (const double *)bt->view.buf;
    const double *joint = c + QP_HEADER;            /* 8 per joint */
    const double *seg = joint + 8 * n;              /* 6 per segment */
    const double *circ = seg + 6 * nseg;            /* 5 per circle */
    double *H = (double *)bo->view.buf, *g = H + n * n, *G = g + n, *h = G + m * n, *lo = h + m, *hi = lo + n;
    double *d = hi + n, *J = d + m, *e = J + 2 * n, *outside = e + 2;

    double sign[MAX_JOINTS], ox[MAX_JOINTS], oy[MAX_JOINTS], ex[MAX_JOINTS], ey[MAX_JOINTS];
    for (int k = 0; k < n; k++) sign[k] = joint[8 * k + 1];
    frames(n, joint, 8, q, ox, oy, ex, ey);

    /* task point and its xy Jacobian: column k <= j is s_k z x (p - o_k) */
    const int je = (int)c[QP_EE_JOINT];
    double px, py;
    place(je, c[QP_EE_X], c[QP_EE_Y], ox, oy, ex, ey, &px, &py);
    double *Jx = J, *Jy = J + n;
    for (int k = 0; k < n; k++) {
        if (k <= je) {
            Jx[k] = -sign[k] * (py - oy[k]);
            Jy[k] = sign[k] * (px - ox[k]);
        } else {
            Jx[k] = 0.0;
            Jy[k] = 0.0;
        }
    }
    e[0] = target[0] - px;
    e[1] = target[1] - py;

    /* H = J^T J + reg I, g = -J^T e - w_p k_p (q_ref - q) */
    const double reg = c[QP_REG], pc = c[QP_POSTURE];
    for (int a = 0; a < n; a++) {
        for (int b = a; b < n; b++) {
            double v = Jx[a] * Jx[b] + Jy[a] * Jy[b];
            if (a == b) v += reg;
            H[a * n + b] = v;
            H[b * n + a] = v;
        }
        g[a] = -(Jx[a] * e[0] + Jy[a] * e[1]);
        if (pc != 0.0) g[a] -= pc * (joint[8 * a + 7] - q[a]);
    }

    /* box: max(q_min - q, -vmax dt) <= dq <= min(q_max - q, vmax dt) */
    const int has_qlim = c[QP_HAS_QLIM] != 0.0, has_vmax = c[QP_HAS_VMAX] != 0.0;
    double lo_max = -INFINITY, hi_min = INFINITY;
    for (int k = 0; k < n; k++) {
        const double *jk = joint + 8 * k;
        double l = -INFINITY, u = INFINITY;
        if (has_qlim) {
            l = jk[4] - q[k];
            u = jk[5] - q[k];
        }
        if (has_vmax) {
            if (l < -jk[6] || !has_qlim) l = -jk[6];
            if (u > jk[6] || !has_qlim) u = jk[6];
        }
        lo[k] = l;
        hi[k] = u;
        if (l > lo_max) lo_max = l;
        if (u < hi_min) hi_min = u;
    }
    outside[0] = (has_qlim && (lo_max > OUTSIDE_TOL || hi_min < -OUTSIDE_TOL)) ? 1.0 : 0.0;

    /* dampers: closest point p = a + t u of each segment to each circle, -n^T J_p dq <= gain (d - d_s) - dt n.v */
    const double gain = c[QP_GAIN], d_s = c[QP_DS], d_infl = c[QP_DINFL], dt = c[QP_DT];
    const int ff = c[QP_FF] != 0.0;
    double dmin = INFINITY;
    int row = 0;
    for (int ci = 0; ci < ncirc; ci++) {
        const double *cc = circ + 5 * ci;
        for (int si = 0; si < nseg; si++, row++) {
            const double *s = seg + 6 * si;
            const int sj = (int)s[0];
            double ax, ay, ux = s[3], uy = s[4];
            place(sj, s[1], s[2], ox, oy, ex, ey, &ax, &ay);
            if (sj >= 0) { /* u rotates with the link */
                ux = ex[sj] * s[3] - ey[sj] * s[4];
                uy = ey[sj] * s[3] + ex[sj] * s[4];
            }
            double wx = ax - cc[0], wy = ay - cc[1];
            double t = -(wx * ux + wy * uy) * s[5];
            t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
            double dx = wx + t * ux, dy = wy + t * uy;
            double rho = hypot(dx, dy);
            double dist = rho - cc[2];
            double *Gr = G + row * n;
            d[row] = dist;
            if (dist < dmin) dmin = dist;
            if (dist >= d_infl) {
                h[row] = INFINITY;
                for (int k = 0; k < n; k++) Gr[k] = 0.0;
                continue;
            }
            double inv = 1.0 / (rho > EPS ? rho : EPS);
            double nx = dx * inv, ny = dy * inv;
            double ppx = ax + t * ux, ppy = ay + t * uy;
            for (int k = 0; k < n; k++)
                Gr[k] = k <= sj ? sign[k] * (nx * (ppy - oy[k]) - ny * (ppx - ox[k])) : 0.0;
            h[row] = gain * (dist - d_s) - (ff ? dt * (nx * cc[3] + ny * cc[4]) : 0.0);
        }
    }
    result = PyFloat_FromDouble(dmin);
done:
    release_all(bufs, 4);
    return result;
}

/*
 * gpm_step(consts, q, target, scale, out) -> (det(J J^T), lambda_min(J J^T), sum U, |z|, whether sum dq is finite)
 *
 * consts: header (GPM_*), then per joint [beta, sign, tx, ty] (4n), per control point [joint, lx, ly]
 * (3 each), per circle [cx, cy, r] (3 each). out: dq (n). When det(J J^T) = 0, out is left unchanged.
 */
static PyObject *gpm_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 5, "gpm_step(consts, q, target, scale, out)") < 0) return NULL;
    Buf bufs[4], *const bc = bufs, *const bq = bufs + 1, *const bt = bufs + 2, *const bo = bufs + 3;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    double scale = PyFloat_AsDouble(args[3]);
    if (scale == -1.0 && PyErr_Occurred()) return NULL;
    if (get_buf(args[0], bc, 0, 0, GPM_HEADER, "consts") < 0) goto done;
    const double *c = (const double *)bc->view.buf;
    const int n = (int)c[GPM_N], npts = (int)c[GPM_NPTS], ncirc = (int)c[GPM_NCIRC];
    if (n < 1 || n > MAX_JOINTS || npts < 0 || ncirc < 0 || bc->view.len / 8 < GPM_HEADER + 4 * n + 3 * npts + 3 * ncirc) {
        PyErr_SetString(PyExc_ValueError, "consts is not a packed planar GPM description");
        goto done;
    }
    if (get_buf(args[1], bq, 0, 0, n, "q") < 0 || get_buf(args[2], bt, 0, 0, 2, "target") < 0 ||
        get_buf(args[4], bo, 1, 0, n, "out") < 0)
        goto done;
    const double *q = (const double *)bq->view.buf, *target = (const double *)bt->view.buf;
    const double *joint = c + GPM_HEADER, *pts = joint + 4 * n, *circ = pts + 3 * npts;
    double *dq = (double *)bo->view.buf;

    double sign[MAX_JOINTS], ox[MAX_JOINTS], oy[MAX_JOINTS], ex[MAX_JOINTS], ey[MAX_JOINTS];
    for (int k = 0; k < n; k++) sign[k] = joint[4 * k + 1];
    frames(n, joint, 4, q, ox, oy, ex, ey);
    const int je = (int)c[GPM_EE_JOINT];
    double px, py;
    place(je, c[GPM_EE_X], c[GPM_EE_Y], ox, oy, ex, ey, &px, &py);

    /* per joint: A0 = sum w_j conj(n_j), A1 = sum w_j conj(n_j) p_j over the points fixed to it (complex) */
    double A0r[MAX_JOINTS] = {0}, A0i[MAX_JOINTS] = {0}, A1r[MAX_JOINTS] = {0}, A1i[MAX_JOINTS] = {0};
    const double eta = c[GPM_ETA], rho0 = c[GPM_RHO0], floor_ = c[GPM_FLOOR], inv0 = 1.0 / rho0;
    double U = 0.0;
    for (int ci = 0; ci < ncirc; ci++) {
        const double *cc = circ + 3 * ci;
        for (int pi = 0; pi < npts; pi++) {
            const double *pt = pts + 3 * pi;
            const int pj = (int)pt[0];
            double qx, qy;
            place(pj, pt[1], pt[2], ox, oy, ex, ey, &qx, &qy);
            double dx = qx - cc[0], dy = qy - cc[1];
            double rho = hypot(dx, dy);
            double dist = rho - cc[2];
            double rf = dist > floor_ ? dist : floor_;
            if (rf > rho0) continue;
            double k1 = 1.0 / rf - inv0;
            U += 0.5 * eta * k1 * k1;
            if (pj < 0) continue;
            double cnr = 1.0, cni = 0.0; /* conj(n) */
            if (rho > EPS) {
                cnr = dx / rho;
                cni = -dy / rho;
            }
            double wgt = eta * k1 / (rf * rf);
            cnr *= wgt;
            cni *= wgt;
            A0r[pj] += cnr;
            A0i[pj] += cni;
            A1r[pj] += cnr * qx - cni * qy;
            A1i[pj] += cnr * qy + cni * qx;
        }
    }
    /* zeta_k = Im(S0_k o_k) - Im(S1_k) with suffix sums S; J J^T = [[a, b], [b, dd]], J z = (-Im, Re)(sum D_k zeta_k) */
    double zeta[MAX_JOINTS], Dx[MAX_JOINTS], Dy[MAX_JOINTS];
    double s0r = 0, s0i = 0, s1i = 0, a = 0, b = 0, dd = 0, zz = 0, jzr = 0, jzi = 0;
    for (int k = n - 1; k >= 0; k--) {
        s0r += A0r[k];
        s0i += A0i[k];
        s1i += A1i[k];
        double v = scale * ((s0r * oy[k] + s0i * ox[k]) - s1i);
        zeta[k] = v;
        zz += v * v;
        if (k <= je) {
            double x = px - ox[k], y = py - oy[k];
            Dx[k] = x;
            Dy[k] = y;
            a += y * y;
            b -= x * y;
            dd += x * x;
            jzr += x * v;
            jzi += y * v;
        } else {
            Dx[k] = 0.0;
            Dy[k] = 0.0;
        }
    }
    double det = a * dd - b * b;
    double lam = 0.5 * (a + dd - hypot(a - dd, 2.0 * b));
    double total = NAN;
    if (det != 0.0) {
        double r0 = target[0] - px + jzi, r1 = target[1] - py - jzr;
        double c1 = (a * r1 - b * r0) / det, c0 = (dd * r0 - b * r1) / det;
        /* dq_k = s_k (Re(D_k (c1 + i c0)) + zeta_k) */
        total = 0.0;
        for (int k = 0; k < n; k++) {
            dq[k] = sign[k] * (Dx[k] * c1 - Dy[k] * c0 + zeta[k]);
            total += dq[k];
        }
    }
    result = Py_BuildValue("(ddddO)", det, lam, U, sqrt(zz), isfinite(total) ? Py_True : Py_False);
done:
    release_all(bufs, 4);
    return result;
}

static PyMethodDef methods[] = {
    {"qp_terms", (PyCFunction)(void (*)(void))qp_terms, METH_FASTCALL,
     "qp_terms(consts, q, target, out) -> min d: the planar QP terms into out (see qpik.planar.PlanarQP)."},
    {"gpm_step", (PyCFunction)(void (*)(void))gpm_step, METH_FASTCALL,
     "gpm_step(consts, q, target, scale, out) -> (det, lambda_min, U, |z|, finite): GPM's dq into out "
     "(see qpik.planar.PlanarGPM)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_planar_kernel",
                                    "Compiled per-sample terms of qpik.planar (see qpik/planar.py).", -1, methods,
                                    NULL, NULL, NULL, NULL};

/* LAYOUT: the version of the packing above; qpik.planar uses the kernel only when it knows this layout. */
PyMODINIT_FUNC PyInit__planar_kernel(void) {
    PyObject *mod = PyModule_Create(&module);
    if (mod != NULL && PyModule_AddIntConstant(mod, "LAYOUT", 2) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
