/*
 * qpik._cascade_kernel: the small dense steps of the HQP cascade (qpik/controllers/hqp.py) in C.
 *
 * A level of the cascade is first tried in closed form (the relaxation without inequalities; its optimum is
 * the level's QP solution whenever it meets the box): damped least squares for a task level with no
 * frozen equalities, the Euclidean projection onto the frozen equalities for a level of identity tasks. The
 * per-level residuals are sums of squared violations. hqp.py holds the same steps on numpy (the path taken
 * when this extension is not built, and the reference of the tests).
 *
 * Matrices are C-contiguous float64 buffers (read through the buffer protocol; nothing is allocated per
 * call except the returned number); sizes are those of the Δq of an arm (n <= MAX_N).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define MAX_N 64

typedef struct {
    Py_buffer view;
    int held;
    Py_ssize_t len; /* number of doubles */
    double *p;
} Buf;

/* Read ``obj`` as float64 (writable when asked); ``obj`` may be None when ``optional``. */
static int get_buf(PyObject *obj, Buf *b, int writable, int optional, const char *what) {
    b->held = 0;
    b->len = 0;
    b->p = NULL;
    if (optional && obj == Py_None) return 0;
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) return -1;
    b->held = 1;
    if (b->view.itemsize != 8 || b->view.format == NULL || strcmp(b->view.format, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a contiguous float64 array", what);
        return -1;
    }
    b->len = b->view.len / 8;
    b->p = (double *)b->view.buf;
    return 0;
}

static void release(Buf *b) {
    if (b->held) PyBuffer_Release(&b->view);
    b->held = 0;
}

static int size_error(const char *what, Py_ssize_t got, Py_ssize_t want) {
    PyErr_Format(PyExc_ValueError, "%s holds %zd values, %zd expected", what, got, want);
    return -1;
}

/* In-place Cholesky A = L Lᵀ of the k×k matrix A (row-major, lower triangle used); 0, or -1 if not PD. */
static int cholesky(double *A, int k) {
    for (int j = 0; j < k; j++) {
        double s = A[j * k + j];
        for (int p = 0; p < j; p++) s -= A[j * k + p] * A[j * k + p];
        if (!(s > 0.0)) return -1;
        double d = sqrt(s);
        A[j * k + j] = d;
        for (int i = j + 1; i < k; i++) {
            double t = A[i * k + j];
            for (int p = 0; p < j; p++) t -= A[i * k + p] * A[j * k + p];
            A[i * k + j] = t / d;
        }
    }
    return 0;
}

/* Solve L Lᵀ y = r in place (r becomes y). */
static void cholesky_solve(const double *L, int k, double *r) {
    for (int i = 0; i < k; i++) {
        double t = r[i];
        for (int p = 0; p < i; p++) t -= L[i * k + p] * r[p];
        r[i] = t / L[i * k + i];
    }
    for (int i = k - 1; i >= 0; i--) {
        double t = r[i];
        for (int p = i + 1; p < k; p++) t -= L[p * k + i] * r[p];
        r[i] = t / L[i * k + i];
    }
}

static int within(const double *x, const double *lo, const double *hi, int n) {
    for (int i = 0; i < n; i++)
        if (!(lo[i] <= x[i] && x[i] <= hi[i])) return 0; /* also 0 for NaN */
    return 1;
}

/*
 * damped_ls(E, b, eps, lower, upper, x) -> 1 (x inside the box), 0 (outside), -1 (EᵀE + εI not positive
 * definite): x = (EᵀE + ε I)⁻¹ Eᵀ b, the minimiser of ½‖E x − b‖² + ½ε‖x‖². E is (r, n), x (n,).
 */
static PyObject *damped_ls(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "damped_ls(E, b, eps, lower, upper, x) takes 6 arguments");
        return NULL;
    }
    Buf bE = {0}, bb = {0}, bl = {0}, bu = {0}, bx = {0};
    PyObject *result = NULL;
    double eps = PyFloat_AsDouble(args[2]);
    if (eps == -1.0 && PyErr_Occurred()) return NULL;
    if (get_buf(args[0], &bE, 0, 0, "E") < 0 || get_buf(args[1], &bb, 0, 0, "b") < 0 ||
        get_buf(args[3], &bl, 0, 0, "lower") < 0 || get_buf(args[4], &bu, 0, 0, "upper") < 0 ||
        get_buf(args[5], &bx, 1, 0, "x") < 0)
        goto done;
    const int n = (int)bx.len, r = (int)bb.len;
    if (n < 1 || n > MAX_N) {
        PyErr_Format(PyExc_ValueError, "x must hold 1 to %d values, got %zd", MAX_N, bx.len);
        goto done;
    }
    if ((bE.len != (Py_ssize_t)r * n && size_error("E", bE.len, (Py_ssize_t)r * n) < 0) ||
        (bl.len != n && size_error("lower", bl.len, n) < 0) || (bu.len != n && size_error("upper", bu.len, n) < 0))
        goto done;
    double A[MAX_N * MAX_N], *x = bx.p;
    const double *E = bE.p, *b = bb.p;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j <= i; j++) {
            double s = 0.0;
            for (int k = 0; k < r; k++) s += E[k * n + i] * E[k * n + j];
            A[i * n + j] = s;
        }
        A[i * n + i] += eps;
        double t = 0.0;
        for (int k = 0; k < r; k++) t += E[k * n + i] * b[k];
        x[i] = t;
    }
    long status = -1;
    if (cholesky(A, n) == 0) {
        cholesky_solve(A, n, x);
        status = within(x, bl.p, bu.p, n);
    }
    result = PyLong_FromLong(status);
done:
    release(&bE);
    release(&bb);
    release(&bl);
    release(&bu);
    release(&bx);
    return result;
}

/*
 * projection(x0, F, f, lower, upper, x) -> 1 (F x = f to 1e-9 and x inside the box), 0 (not), -1 (F Fᵀ not
 * positive definite): x = x0 + Fᵀ (F Fᵀ)⁻¹ (f − F x0), the point of {F x = f} closest to x0. F is (p, n).
 */
static PyObject *projection(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "projection(x0, F, f, lower, upper, x) takes 6 arguments");
        return NULL;
    }
    Buf b0 = {0}, bF = {0}, bf = {0}, bl = {0}, bu = {0}, bx = {0};
    PyObject *result = NULL;
    if (get_buf(args[0], &b0, 0, 0, "x0") < 0 || get_buf(args[1], &bF, 0, 0, "F") < 0 ||
        get_buf(args[2], &bf, 0, 0, "f") < 0 || get_buf(args[3], &bl, 0, 0, "lower") < 0 ||
        get_buf(args[4], &bu, 0, 0, "upper") < 0 || get_buf(args[5], &bx, 1, 0, "x") < 0)
        goto done;
    const int n = (int)bx.len, p = (int)bf.len;
    if (n < 1 || n > MAX_N || p > MAX_N) {
        PyErr_Format(PyExc_ValueError, "x must hold 1 to %d values and f at most %d, got %zd and %zd", MAX_N, MAX_N,
                     bx.len, bf.len);
        goto done;
    }
    if ((b0.len != n && size_error("x0", b0.len, n) < 0) ||
        (bF.len != (Py_ssize_t)p * n && size_error("F", bF.len, (Py_ssize_t)p * n) < 0) ||
        (bl.len != n && size_error("lower", bl.len, n) < 0) || (bu.len != n && size_error("upper", bu.len, n) < 0))
        goto done;
    const double *F = bF.p, *f = bf.p, *x0 = b0.p;
    double *x = bx.p, A[MAX_N * MAX_N], y[MAX_N];
    for (int i = 0; i < p; i++) {
        double t = f[i];
        for (int k = 0; k < n; k++) t -= F[i * n + k] * x0[k];
        y[i] = t;
        for (int j = 0; j <= i; j++) {
            double s = 0.0;
            for (int k = 0; k < n; k++) s += F[i * n + k] * F[j * n + k];
            A[i * p + j] = s;
        }
    }
    long status = -1;
    if (p == 0 || cholesky(A, p) == 0) {
        if (p) cholesky_solve(A, p, y);
        for (int k = 0; k < n; k++) {
            double t = x0[k];
            for (int i = 0; i < p; i++) t += F[i * n + k] * y[i];
            x[k] = t;
        }
        double rr = 0.0;
        for (int i = 0; i < p; i++) {
            double t = -f[i];
            for (int k = 0; k < n; k++) t += F[i * n + k] * x[k];
            rr += t * t;
        }
        status = (rr <= 1e-18 && within(x, bl.p, bu.p, n)) ? 1 : 0; /* rr NaN: 0 */
    }
    result = PyLong_FromLong(status);
done:
    release(&b0);
    release(&bF);
    release(&bf);
    release(&bl);
    release(&bu);
    release(&bx);
    return result;
}

/*
 * residual_sq(x, G, h, lower, upper, E, b, w) -> Σ max(G x − h, 0)² + Σ (box violation)² + Σ w (E x − b)²
 * Each pair (G, h), (lower, upper), (E, b) may be None (skipped); w None means unit weights.
 */
static PyObject *residual_sq(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError, "residual_sq(x, G, h, lower, upper, E, b, w) takes 8 arguments");
        return NULL;
    }
    Buf bx = {0}, bG = {0}, bh = {0}, bl = {0}, bu = {0}, bE = {0}, bb = {0}, bw = {0};
    PyObject *result = NULL;
    if (get_buf(args[0], &bx, 0, 0, "x") < 0 || get_buf(args[1], &bG, 0, 1, "G") < 0 ||
        get_buf(args[2], &bh, 0, 1, "h") < 0 || get_buf(args[3], &bl, 0, 1, "lower") < 0 ||
        get_buf(args[4], &bu, 0, 1, "upper") < 0 || get_buf(args[5], &bE, 0, 1, "E") < 0 ||
        get_buf(args[6], &bb, 0, 1, "b") < 0 || get_buf(args[7], &bw, 0, 1, "w") < 0)
        goto done;
    const Py_ssize_t n = bx.len;
    const double *x = bx.p;
    double total = 0.0;
    if (bG.held && bh.held) {
        if (bG.len != bh.len * n && size_error("G", bG.len, bh.len * n) < 0) goto done;
        for (Py_ssize_t i = 0; i < bh.len; i++) {
            double t = -bh.p[i];
            for (Py_ssize_t k = 0; k < n; k++) t += bG.p[i * n + k] * x[k];
            if (t > 0.0) total += t * t;
        }
    }
    if (bl.held && bu.held) {
        if ((bl.len != n && size_error("lower", bl.len, n) < 0) || (bu.len != n && size_error("upper", bu.len, n) < 0))
            goto done;
        for (Py_ssize_t k = 0; k < n; k++) {
            double t = x[k] < bl.p[k] ? bl.p[k] - x[k] : (x[k] > bu.p[k] ? x[k] - bu.p[k] : 0.0);
            total += t * t;
        }
    }
    if (bE.held && bb.held) {
        if ((bE.len != bb.len * n && size_error("E", bE.len, bb.len * n) < 0) ||
            (bw.held && bw.len != bb.len && size_error("w", bw.len, bb.len) < 0))
            goto done;
        for (Py_ssize_t i = 0; i < bb.len; i++) {
            double t = -bb.p[i];
            for (Py_ssize_t k = 0; k < n; k++) t += bE.p[i * n + k] * x[k];
            total += (bw.held ? bw.p[i] : 1.0) * t * t;
        }
    }
    result = PyFloat_FromDouble(total);
done:
    release(&bx);
    release(&bG);
    release(&bh);
    release(&bl);
    release(&bu);
    release(&bE);
    release(&bb);
    release(&bw);
    return result;
}

/*
 * kkt_qp(H, c, E, f, G, up, active, lower, upper, x) -> 1 (accepted), 0 (rejected), -1 (singular)
 *
 * The level's QP  min ½ xᵀH x − cᵀx  s.t.  E x = f,  G x <= up,  lower <= x <= upper  solved on a guessed
 * active set: the rows of G flagged in ``active`` (nonzero) are taken as equalities with E, the others and
 * the box are left out, and the point is accepted when it is the QP's solution, i.e. when the KKT
 * conditions hold (convex QP: they are sufficient): the multipliers ν of the active G rows are >= 0
 * (stationarity H x − c + Eᵀλ + G_Aᵀν = 0), every row of G holds to 1e-10, x lies in the box (strictly:
 * an active bound is left to the QP backend), and E x = f, G_A x = up_A to 1e-9.
 *
 * With F = [E; G_A] and H = L Lᵀ: Y = L⁻¹Fᵀ, (YᵀY) μ = Yᵀ(L⁻¹c) − [f; up_A], x = L⁻ᵀ(L⁻¹c − Y μ).
 * On acceptance ``active`` is rewritten with the rows at their bound at x (G x >= up − 1e-9), the guess
 * of the next level or sample. H (n, n); E (p, n) and f (p,) or None; G (m, n), up (m,), active (m,).
 */
static PyObject *kkt_qp(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 10) {
        PyErr_SetString(PyExc_TypeError, "kkt_qp(H, c, E, f, G, up, active, lower, upper, x) takes 10 arguments");
        return NULL;
    }
    Buf bH = {0}, bc = {0}, bE = {0}, bf = {0}, bG = {0}, bu = {0}, ba = {0}, bl = {0}, bh = {0}, bx = {0};
    PyObject *result = NULL;
    if (get_buf(args[0], &bH, 0, 0, "H") < 0 || get_buf(args[1], &bc, 0, 0, "c") < 0 ||
        get_buf(args[2], &bE, 0, 1, "E") < 0 || get_buf(args[3], &bf, 0, 1, "f") < 0 ||
        get_buf(args[4], &bG, 0, 0, "G") < 0 || get_buf(args[5], &bu, 0, 0, "up") < 0 ||
        get_buf(args[6], &ba, 1, 0, "active") < 0 || get_buf(args[7], &bl, 0, 0, "lower") < 0 ||
        get_buf(args[8], &bh, 0, 0, "upper") < 0 || get_buf(args[9], &bx, 1, 0, "x") < 0)
        goto done;
    const int n = (int)bx.len, m = (int)bu.len, pe = bf.held ? (int)bf.len : 0;
    if (n < 1 || n > MAX_N) {
        PyErr_Format(PyExc_ValueError, "x must hold 1 to %d values, got %zd", MAX_N, bx.len);
        goto done;
    }
    if ((bH.len != (Py_ssize_t)n * n && size_error("H", bH.len, (Py_ssize_t)n * n) < 0) ||
        (bc.len != n && size_error("c", bc.len, n) < 0) ||
        (bE.held != bf.held && size_error("E and f (both or neither)", 0, 1) < 0) ||
        (bE.held && bE.len != (Py_ssize_t)pe * n && size_error("E", bE.len, (Py_ssize_t)pe * n) < 0) ||
        (bG.len != (Py_ssize_t)m * n && size_error("G", bG.len, (Py_ssize_t)m * n) < 0) ||
        (ba.len != m && size_error("active", ba.len, m) < 0) || (bl.len != n && size_error("lower", bl.len, n) < 0) ||
        (bh.len != n && size_error("upper", bh.len, n) < 0))
        goto done;
    const double *F_rows[MAX_N];
    double rhs[MAX_N];
    int p = 0;
    long status = 0;
    if (pe > n) goto finish; /* more equalities than joints: left to the QP backend */
    for (int i = 0; i < pe; i++) {
        F_rows[p] = bE.p + (size_t)i * n;
        rhs[p++] = bf.p[i];
    }
    for (int i = 0; i < m; i++) {
        if (ba.p[i] == 0.0) continue;
        if (p >= n) goto finish; /* more active rows than joints: left to the QP backend */
        F_rows[p] = bG.p + (size_t)i * n;
        rhs[p++] = bu.p[i];
    }
    double L[MAX_N * MAX_N], Y[MAX_N * MAX_N], S[MAX_N * MAX_N], z[MAX_N], mu[MAX_N];
    double *x = bx.p;
    status = -1;
    memcpy(L, bH.p, sizeof(double) * n * n);
    if (cholesky(L, n) < 0) goto finish;
    /* z = L⁻¹ c; column j of Y = L⁻¹ F_jᵀ (stored row-major as Y[j * n + k]) */
    for (int k = 0; k < n; k++) {
        double t = bc.p[k];
        for (int q = 0; q < k; q++) t -= L[k * n + q] * z[q];
        z[k] = t / L[k * n + k];
    }
    for (int j = 0; j < p; j++) {
        double *y = Y + (size_t)j * n;
        for (int k = 0; k < n; k++) {
            double t = F_rows[j][k];
            for (int q = 0; q < k; q++) t -= L[k * n + q] * y[q];
            y[k] = t / L[k * n + k];
        }
    }
    for (int i = 0; i < p; i++) {
        double t = -rhs[i];
        for (int k = 0; k < n; k++) t += Y[i * n + k] * z[k];
        mu[i] = t;
        for (int j = 0; j <= i; j++) {
            double v = 0.0;
            for (int k = 0; k < n; k++) v += Y[i * n + k] * Y[j * n + k];
            S[i * p + j] = v;
        }
    }
    if (p && cholesky(S, p) < 0) goto finish;
    if (p) cholesky_solve(S, p, mu);
    /* x = L⁻ᵀ (z − Y μ) */
    for (int k = 0; k < n; k++) {
        double t = z[k];
        for (int j = 0; j < p; j++) t -= Y[j * n + k] * mu[j];
        x[k] = t;
    }
    for (int k = n - 1; k >= 0; k--) {
        double t = x[k];
        for (int q = k + 1; q < n; q++) t -= L[q * n + k] * x[q];
        x[k] = t / L[k * n + k];
    }
    status = 0;
    for (int j = pe; j < p; j++)
        if (!(mu[j] >= 0.0)) goto finish;
    double rr = 0.0;
    for (int j = 0; j < p; j++) {
        double t = -rhs[j];
        for (int k = 0; k < n; k++) t += F_rows[j][k] * x[k];
        rr += t * t;
    }
    if (!(rr <= 1e-18)) goto finish;
    for (int k = 0; k < n; k++)
        if (!(bl.p[k] < x[k] && x[k] < bh.p[k])) goto finish;
    double at_bound[MAX_N * 4];
    if (m > MAX_N * 4) goto finish;
    for (int i = 0; i < m; i++) {
        double t = -bu.p[i];
        for (int k = 0; k < n; k++) t += bG.p[(size_t)i * n + k] * x[k];
        if (!(t <= 1e-10)) goto finish; /* also for NaN */
        at_bound[i] = t >= -1e-9 ? 1.0 : 0.0;
    }
    memcpy(ba.p, at_bound, sizeof(double) * m);
    status = 1;
finish:
    result = PyLong_FromLong(status);
done:
    release(&bH);
    release(&bc);
    release(&bE);
    release(&bf);
    release(&bG);
    release(&bu);
    release(&ba);
    release(&bl);
    release(&bh);
    release(&bx);
    return result;
}

static PyMethodDef methods[] = {
    {"damped_ls", (PyCFunction)(void (*)(void))damped_ls, METH_FASTCALL,
     "damped_ls(E, b, eps, lower, upper, x) -> 1 inside the box, 0 outside, -1 not PD: x = (EᵀE + εI)⁻¹Eᵀb."},
    {"projection", (PyCFunction)(void (*)(void))projection, METH_FASTCALL,
     "projection(x0, F, f, lower, upper, x) -> 1 feasible, 0 not, -1 singular: x = x0 + Fᵀ(FFᵀ)⁻¹(f − F x0)."},
    {"kkt_qp", (PyCFunction)(void (*)(void))kkt_qp, METH_FASTCALL,
     "kkt_qp(H, c, E, f, G, up, active, lower, upper, x) -> 1 accepted, 0 rejected, -1 singular: the QP on a "
     "guessed active set, accepted when the KKT conditions hold."},
    {"residual_sq", (PyCFunction)(void (*)(void))residual_sq, METH_FASTCALL,
     "residual_sq(x, G, h, lower, upper, E, b, w) -> squared violations of G x <= h, the box and E x = b."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_cascade_kernel",
                                    "Compiled dense steps of the HQP cascade (see qpik/controllers/hqp.py).",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

PyMODINIT_FUNC PyInit__cascade_kernel(void) { return PyModule_Create(&module); }
