/*
 * qpik._qp_kernel: the small dense steps of the problem's levels (qpik/problem/weighted.py, cascade.py)
 * and the frame task's pose error, in C.
 *
 * The weighted QP's objective (H = JᵀWJ + λI, g = −JᵀWe − w_p k_p (q_ref ⊖ q)) and its box (the joint and
 * velocity limits intersected) in one call each.
 *
 * A level of the cascade is first tried in closed form: its equality-constrained QP on a guessed active set of
 * the frozen pair rows (empty: the relaxation without inequalities), accepted when the KKT conditions
 * hold, which makes it the level's QP solution. The per-level residuals are sums of squared violations. hqp.py holds the same steps on numpy (the path taken
 * when this extension is not built, and the reference of the tests).
 *
 * Matrices are C-contiguous float64 buffers (read through the buffer protocol; nothing is allocated per
 * call except the returned number); sizes are those of the Δq of an arm (n <= MAX_N).
 */
#include "_kernel_buffers.h"
#include <math.h>
#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#define MAX_N 64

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
 * residual_sq(x, G, h, lower, upper, E, b, w) -> Σ max(G x − h, 0)² + Σ (box violation)² + Σ w (E x − b)²
 * Each pair (G, h), (lower, upper), (E, b) may be None (skipped); w None means unit weights.
 */
static PyObject *residual_sq(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 8, "residual_sq(x, G, h, lower, upper, E, b, w)") < 0) return NULL;
    Buf bufs[8], *const bx = bufs, *const bG = bufs + 1, *const bh = bufs + 2, *const bl = bufs + 3,
                 *const bu = bufs + 4, *const bE = bufs + 5, *const bb = bufs + 6, *const bw = bufs + 7;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    if (get_buf(args[0], bx, 0, 0, 0, "x") < 0 || get_buf(args[1], bG, 0, 1, 0, "G") < 0 ||
        get_buf(args[2], bh, 0, 1, 0, "h") < 0 || get_buf(args[3], bl, 0, 1, 0, "lower") < 0 ||
        get_buf(args[4], bu, 0, 1, 0, "upper") < 0 || get_buf(args[5], bE, 0, 1, 0, "E") < 0 ||
        get_buf(args[6], bb, 0, 1, 0, "b") < 0 || get_buf(args[7], bw, 0, 1, 0, "w") < 0)
        goto done;
    const Py_ssize_t n = bx->len;
    const double *x = bx->p;
    double total = 0.0;
    if (bG->held && bh->held) {
        if (bG->len != bh->len * n && size_error("G", bG->len, bh->len * n) < 0) goto done;
        for (Py_ssize_t i = 0; i < bh->len; i++) {
            double t = -bh->p[i];
            for (Py_ssize_t k = 0; k < n; k++) t += bG->p[i * n + k] * x[k];
            if (t > 0.0) total += t * t;
        }
    }
    if (bl->held && bu->held) {
        if ((bl->len != n && size_error("lower", bl->len, n) < 0) || (bu->len != n && size_error("upper", bu->len, n) < 0))
            goto done;
        for (Py_ssize_t k = 0; k < n; k++) {
            double t = x[k] < bl->p[k] ? bl->p[k] - x[k] : (x[k] > bu->p[k] ? x[k] - bu->p[k] : 0.0);
            total += t * t;
        }
    }
    if (bE->held && bb->held) {
        if ((bE->len != bb->len * n && size_error("E", bE->len, bb->len * n) < 0) ||
            (bw->held && bw->len != bb->len && size_error("w", bw->len, bb->len) < 0))
            goto done;
        for (Py_ssize_t i = 0; i < bb->len; i++) {
            double t = -bb->p[i];
            for (Py_ssize_t k = 0; k < n; k++) t += bE->p[i * n + k] * x[k];
            total += (bw->held ? bw->p[i] : 1.0) * t * t;
        }
    }
    result = PyFloat_FromDouble(total);
done:
    release_all(bufs, 8);
    return result;
}

/*
 * level_qp(Et, bt, eps, E, f, G, up, active, lower, upper, x) -> 1 (accepted), 0 (rejected), -1 (singular)
 *
 * A level of the cascade,  min ½‖Et x − bt‖² + ½ε‖x‖²  s.t.  E x = f (frozen equalities),  G x <= up (frozen
 * pair rows),  lower <= x <= upper,  solved on a guessed active set: the rows of G flagged in ``active``
 * (nonzero) are taken as equalities with E, the other rows and the box are left out. The point is accepted
 * when it is the QP's solution, i.e. when the KKT conditions hold (they are sufficient for this convex
 * QP): the multipliers ν of the active G rows are >= 0 (stationarity H x − c + Eᵀλ + G_Aᵀν = 0 with
 * H = EtᵀEt + εI, c = Etᵀbt), E x = f and G_A x = up_A hold to 1e-9, every row of G to 1e-10, and x lies in
 * the box. With no active row this is the relaxation without inequalities (damped least squares, or the
 * projection onto the frozen equalities), whose optimum is the QP's whenever it is feasible.
 *
 * With F = [E; G_A] and H = L Lᵀ: Y = L⁻¹Fᵀ, (YᵀY) μ = Yᵀ(L⁻¹c) − [f; up_A], x = L⁻ᵀ(L⁻¹c − Y μ).
 * On acceptance ``active`` is rewritten with the rows at their bound at x (G x >= up − 1e-9): the guess of
 * the next level or sample. Et (r, n), bt (r,); E (p, n) and f (p,), G (m, n), up (m,), active (m,): each
 * pair may be None.
 */
static PyObject *level_qp(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 11, "level_qp(Et, bt, eps, E, f, G, up, active, lower, upper, x)") < 0) return NULL;
    Buf bufs[10], *const bT = bufs, *const bt = bufs + 1, *const bE = bufs + 2, *const bf = bufs + 3,
                  *const bG = bufs + 4, *const bu = bufs + 5, *const ba = bufs + 6, *const bl = bufs + 7,
                  *const bh = bufs + 8, *const bx = bufs + 9;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    double eps = PyFloat_AsDouble(args[2]);
    if (eps == -1.0 && PyErr_Occurred()) return NULL;
    if (get_buf(args[0], bT, 0, 0, 0, "Et") < 0 || get_buf(args[1], bt, 0, 0, 0, "bt") < 0 ||
        get_buf(args[3], bE, 0, 1, 0, "E") < 0 || get_buf(args[4], bf, 0, 1, 0, "f") < 0 ||
        get_buf(args[5], bG, 0, 1, 0, "G") < 0 || get_buf(args[6], bu, 0, 1, 0, "up") < 0 ||
        get_buf(args[7], ba, 1, 1, 0, "active") < 0 || get_buf(args[8], bl, 0, 0, 0, "lower") < 0 ||
        get_buf(args[9], bh, 0, 0, 0, "upper") < 0 || get_buf(args[10], bx, 1, 0, 0, "x") < 0)
        goto done;
    const int n = (int)bx->len, r = (int)bt->len, pe = bf->held ? (int)bf->len : 0, m = bu->held ? (int)bu->len : 0;
    if (n < 1 || n > MAX_N) {
        PyErr_Format(PyExc_ValueError, "x must hold 1 to %d values, got %zd", MAX_N, bx->len);
        goto done;
    }
    if ((bT->len != (Py_ssize_t)r * n && size_error("Et", bT->len, (Py_ssize_t)r * n) < 0) ||
        (bE->held != bf->held && size_error("E and f (both or neither)", 0, 1) < 0) ||
        (bE->held && bE->len != (Py_ssize_t)pe * n && size_error("E", bE->len, (Py_ssize_t)pe * n) < 0) ||
        ((bG->held != bu->held || bG->held != ba->held) && size_error("G, up and active (all or none)", 0, 1) < 0) ||
        (bG->held && bG->len != (Py_ssize_t)m * n && size_error("G", bG->len, (Py_ssize_t)m * n) < 0) ||
        (ba->held && ba->len != m && size_error("active", ba->len, m) < 0) ||
        (bl->len != n && size_error("lower", bl->len, n) < 0) || (bh->len != n && size_error("upper", bh->len, n) < 0))
        goto done;
    const double *F_rows[MAX_N];
    double rhs[MAX_N];
    int p = 0;
    long status = 0;
    if (pe > n || m > 4 * MAX_N) goto finish; /* more equalities than joints: left to the QP backend */
    for (int i = 0; i < pe; i++) {
        F_rows[p] = bE->p + (size_t)i * n;
        rhs[p++] = bf->p[i];
    }
    for (int i = 0; i < m; i++) {
        if (ba->p[i] == 0.0) continue;
        if (p >= n) goto finish; /* more active rows than joints: left to the QP backend */
        F_rows[p] = bG->p + (size_t)i * n;
        rhs[p++] = bu->p[i];
    }
    double L[MAX_N * MAX_N], Y[MAX_N * MAX_N], S[MAX_N * MAX_N], z[MAX_N], mu[MAX_N];
    double *x = bx->p;
    const double *T = bT->p;
    status = -1;
    /* H = EtᵀEt + εI (lower triangle), c = Etᵀbt (in z) */
    for (int i = 0; i < n; i++) {
        for (int j = 0; j <= i; j++) {
            double v = 0.0;
            for (int k = 0; k < r; k++) v += T[k * n + i] * T[k * n + j];
            L[i * n + j] = v;
        }
        L[i * n + i] += eps;
        double c = 0.0;
        for (int k = 0; k < r; k++) c += T[k * n + i] * bt->p[k];
        z[i] = c;
    }
    if (cholesky(L, n) < 0) goto finish;
    /* z = L⁻¹ c; row j of Y = (L⁻¹ F_jᵀ)ᵀ */
    for (int k = 0; k < n; k++) {
        double t = z[k];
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
    if (!(rr <= 1e-18) || !within(x, bl->p, bh->p, n)) goto finish; /* also for NaN */
    double at_bound[MAX_N * 4];
    for (int i = 0; i < m; i++) {
        double t = -bu->p[i];
        for (int k = 0; k < n; k++) t += bG->p[(size_t)i * n + k] * x[k];
        if (!(t <= 1e-10)) goto finish;
        at_bound[i] = t >= -1e-9 ? 1.0 : 0.0;
    }
    if (m) memcpy(ba->p, at_bound, sizeof(double) * m);
    status = 1;
finish:
    result = PyLong_FromLong(status);
done:
    release_all(bufs, 10);
    return result;
}

/*
 * ls_objective(J, e, w, reg, pc, p, H, g) -> None
 *
 * H = JᵀWJ + reg I and g = −JᵀWe − pc p, the objective ½ΔqᵀHΔq + gᵀΔq of ½‖W^{1/2}(J Δq − e)‖² + ½ reg‖Δq‖²
 * − pc pᵀΔq. J (r, n), e (r,), w (r,) or None (W = I), p (n,) or None; H (n, n) and g (n,) are written.
 */
static PyObject *ls_objective(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 8, "ls_objective(J, e, w, reg, pc, p, H, g)") < 0) return NULL;
    Buf bufs[6], *const bJ = bufs, *const be = bufs + 1, *const bw = bufs + 2, *const bp = bufs + 3,
                 *const bH = bufs + 4, *const bg = bufs + 5;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    double reg = PyFloat_AsDouble(args[3]), pc = PyFloat_AsDouble(args[4]);
    if (PyErr_Occurred()) return NULL;
    if (get_buf(args[0], bJ, 0, 0, 0, "J") < 0 || get_buf(args[1], be, 0, 0, 0, "e") < 0 ||
        get_buf(args[2], bw, 0, 1, 0, "w") < 0 || get_buf(args[5], bp, 0, 1, 0, "p") < 0 ||
        get_buf(args[6], bH, 1, 0, 0, "H") < 0 || get_buf(args[7], bg, 1, 0, 0, "g") < 0)
        goto done;
    const Py_ssize_t r = be->len, n = bg->len;
    if ((bJ->len != r * n && size_error("J", bJ->len, r * n) < 0) ||
        (bH->len != n * n && size_error("H", bH->len, n * n) < 0) ||
        (bw->held && bw->len != r && size_error("w", bw->len, r) < 0) ||
        (bp->held && bp->len != n && size_error("p", bp->len, n) < 0))
        goto done;
    const double *J = bJ->p, *e = be->p;
    double *H = bH->p, *g = bg->p;
    for (Py_ssize_t i = 0; i < n; i++) {
        for (Py_ssize_t j = i; j < n; j++) {
            double v = 0.0;
            for (Py_ssize_t k = 0; k < r; k++) v += (bw->held ? bw->p[k] : 1.0) * J[k * n + i] * J[k * n + j];
            if (i == j) v += reg;
            H[i * n + j] = v;
            H[j * n + i] = v;
        }
        double t = 0.0;
        for (Py_ssize_t k = 0; k < r; k++) t += (bw->held ? bw->p[k] : 1.0) * J[k * n + i] * e[k];
        g[i] = -t - (bp->held ? pc * bp->p[i] : 0.0);
    }
    result = Py_NewRef(Py_None);
done:
    release_all(bufs, 6);
    return result;
}

/*
 * box(qmin, qmax, vdt, q, lower, upper, tol) -> whether q lies outside its joint limits by more than tol
 *
 * lower = max(qmin − q, −vdt), upper = min(qmax − q, vdt) [rad]: the joint position limits as q_lim − q (vector
 * joints) intersected with the velocity box q̇_max dt. qmin and qmax (both or neither) and vdt may be None.
 */
static PyObject *box(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 7, "box(qmin, qmax, vdt, q, lower, upper, tol)") < 0) return NULL;
    Buf bufs[6], *const bmin = bufs, *const bmax = bufs + 1, *const bv = bufs + 2, *const bq = bufs + 3,
                 *const blo = bufs + 4, *const bhi = bufs + 5;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    double tol = PyFloat_AsDouble(args[6]);
    if (tol == -1.0 && PyErr_Occurred()) return NULL;
    if (get_buf(args[0], bmin, 0, 1, 0, "qmin") < 0 || get_buf(args[1], bmax, 0, 1, 0, "qmax") < 0 ||
        get_buf(args[2], bv, 0, 1, 0, "vdt") < 0 || get_buf(args[3], bq, 0, 0, 0, "q") < 0 ||
        get_buf(args[4], blo, 1, 0, 0, "lower") < 0 || get_buf(args[5], bhi, 1, 0, 0, "upper") < 0)
        goto done;
    const Py_ssize_t n = bq->len;
    const int limits = bmin->held;
    if ((bmin->held != bmax->held && size_error("qmin and qmax (both or neither)", 0, 1) < 0) ||
        (limits && bmin->len != n && size_error("qmin", bmin->len, n) < 0) ||
        (limits && bmax->len != n && size_error("qmax", bmax->len, n) < 0) ||
        (bv->held && bv->len != n && size_error("vdt", bv->len, n) < 0) ||
        (blo->len != n && size_error("lower", blo->len, n) < 0) || (bhi->len != n && size_error("upper", bhi->len, n) < 0))
        goto done;
    int outside = 0;
    for (Py_ssize_t k = 0; k < n; k++) {
        double lo = -INFINITY, hi = INFINITY;
        if (limits) {
            lo = bmin->p[k] - bq->p[k];
            hi = bmax->p[k] - bq->p[k];
            if (lo > tol || hi < -tol) outside = 1;
        }
        if (bv->held) {
            if (lo < -bv->p[k]) lo = -bv->p[k];
            if (hi > bv->p[k]) hi = bv->p[k];
        }
        blo->p[k] = lo;
        bhi->p[k] = hi;
    }
    result = PyBool_FromLong(outside);
done:
    release_all(bufs, 6);
    return result;
}

/*
 * pose_error(p_target, R_target, p, R, e) -> None
 *
 * e = [p_target − p ; log₃(R_target Rᵀ)] (6,), the pose error of qpik.tasks.FrameTask in world axes. R_target
 * is row-major (3, 3); R is Pinocchio's rotation, read in place, column-major (a live view's memory). log₃ of
 * E = R_target Rᵀ: with v = (E₂₁ − E₁₂, E₀₂ − E₂₀, E₁₀ − E₀₁) = 2 sin θ a and cos θ = (tr E − 1)/2,
 * θ = atan2(‖v‖/2, cos θ); ω = θ v/(2 sin θ) (= v/2 (1 + θ²/6) for θ < 1e-6), and near θ = π (π − θ < 1e-3)
 * the axis from the symmetric part (E + Eᵀ)/2 − cos θ I = (1 − cos θ) a aᵀ, signed along v.
 */
static PyObject *pose_error(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 5, "pose_error(p_target, R_target, p, R, e)") < 0) return NULL;
    Buf bufs[4], *const bpt = bufs, *const bRt = bufs + 1, *const bp = bufs + 2, *const be = bufs + 3;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    Py_buffer rview;
    int rheld = 0;
    if (get_buf(args[0], bpt, 0, 0, 3, "p_target") < 0 || get_buf(args[1], bRt, 0, 0, 9, "R_target") < 0 ||
        get_buf(args[2], bp, 0, 0, 3, "p") < 0 || get_buf(args[4], be, 1, 0, 6, "e") < 0)
        goto done;
    /* R: a column-major (Fortran-ordered) 3×3 float64 array */
    if (PyObject_GetBuffer(args[3], &rview, PyBUF_F_CONTIGUOUS | PyBUF_FORMAT) < 0) goto done;
    rheld = 1;
    if (rview.itemsize != 8 || rview.format == NULL || strcmp(rview.format, "d") != 0 || rview.len != 72) {
        PyErr_SetString(PyExc_TypeError, "R must be a 3×3 float64 array in column-major order");
        goto done;
    }
    const double *Rt = bRt->p, *Rc = (const double *)rview.buf; /* R[i][j] = Rc[3j + i] */
    double E[9]; /* E = R_target Rᵀ, row-major: E[i][k] = Σ_j Rt[i][j] R[k][j] */
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 3; k++) E[3 * i + k] = Rt[3 * i] * Rc[k] + Rt[3 * i + 1] * Rc[3 + k] + Rt[3 * i + 2] * Rc[6 + k];
    double *e = be->p;
    for (int i = 0; i < 3; i++) e[i] = bpt->p[i] - bp->p[i];
    const double v[3] = {E[7] - E[5], E[2] - E[6], E[3] - E[1]};
    const double c = 0.5 * (E[0] + E[4] + E[8] - 1.0);
    const double s2 = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); /* 2 sin θ */
    const double theta = atan2(0.5 * s2, c);
    if (theta < 1e-6) {
        const double f = 0.5 * (1.0 + theta * theta / 6.0);
        for (int i = 0; i < 3; i++) e[3 + i] = f * v[i];
    } else if (M_PI - theta > 1e-3) {
        const double f = theta / s2;
        for (int i = 0; i < 3; i++) e[3 + i] = f * v[i];
    } else {
        const double oc = 1.0 - c;
        double B[9];
        for (int i = 0; i < 3; i++)
            for (int k = 0; k < 3; k++) B[3 * i + k] = 0.5 * (E[3 * i + k] + E[3 * k + i]) - (i == k ? c : 0.0);
        int m = 0;
        if (B[4] > B[3 * m + m]) m = 1;
        if (B[8] > B[3 * m + m]) m = 2;
        double a[3];
        const double am = sqrt(B[3 * m + m] / oc);
        for (int i = 0; i < 3; i++) a[i] = (i == m) ? am : B[3 * m + i] / (oc * am);
        const double dot = a[0] * v[0] + a[1] * v[1] + a[2] * v[2];
        const double sign = dot < 0.0 ? -1.0 : 1.0;
        const double n = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
        for (int i = 0; i < 3; i++) e[3 + i] = sign * theta * a[i] / n;
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    if (rheld) PyBuffer_Release(&rview);
    release_all(bufs, 4);
    return result;
}

/*
 * nonfinite(n, G, h, lower, upper, E, b) -> -1, or the index of the first entry that cannot be enforced
 *
 * The arrays a level hands its solver, checked before the solve (a QP backend silently drops a row whose
 * comparison with NaN is false): a row i of G x <= h whose h is NaN or −inf or whose G row holds a NaN or
 * ±inf gives i; a box coordinate k whose lower is NaN or +inf or whose upper is NaN or −inf gives m + k
 * (m = len(h)); a task row i whose b or E row is not finite gives m + n + i. G (m, n), h (m,), lower and
 * upper (n,), E (r, n), b (r,); each pair (and E alone) may be None. +inf in h and ±inf on the free side of
 * the box are inactive, not errors.
 */
static PyObject *nonfinite(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 7, "nonfinite(n, G, h, lower, upper, E, b)") < 0) return NULL;
    Buf bufs[6], *const bG = bufs, *const bh = bufs + 1, *const bl = bufs + 2, *const bu = bufs + 3,
                 *const bE = bufs + 4, *const bb = bufs + 5;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    const Py_ssize_t n = PyLong_AsSsize_t(args[0]);
    if (n == -1 && PyErr_Occurred()) return NULL;
    if (get_buf(args[1], bG, 0, 1, 0, "G") < 0 || get_buf(args[2], bh, 0, 1, 0, "h") < 0 ||
        get_buf(args[3], bl, 0, 1, 0, "lower") < 0 || get_buf(args[4], bu, 0, 1, 0, "upper") < 0 ||
        get_buf(args[5], bE, 0, 1, 0, "E") < 0 || get_buf(args[6], bb, 0, 1, 0, "b") < 0)
        goto done;
    const Py_ssize_t m = bh->len;
    if ((bG->held && bG->len != m * n && size_error("G", bG->len, m * n) < 0) ||
        (bl->held && bl->len != n && size_error("lower", bl->len, n) < 0) ||
        (bu->held && bu->len != n && size_error("upper", bu->len, n) < 0) ||
        (bE->held && bE->len != bb->len * n && size_error("E", bE->len, bb->len * n) < 0))
        goto done;
    Py_ssize_t bad = -1;
    for (Py_ssize_t i = 0; i < m && bad < 0; i++) {
        if (!(bh->p[i] > -INFINITY)) bad = i; /* NaN or −inf */
        if (bG->held)
            for (Py_ssize_t k = 0; k < n && bad < 0; k++)
                if (!isfinite(bG->p[i * n + k])) bad = i;
    }
    for (Py_ssize_t k = 0; k < n && bad < 0; k++) {
        if (bl->held && !(bl->p[k] < INFINITY)) bad = m + k;
        if (bu->held && !(bu->p[k] > -INFINITY)) bad = m + k;
    }
    for (Py_ssize_t i = 0; i < bb->len && bad < 0; i++) {
        if (!isfinite(bb->p[i])) bad = m + n + i;
        if (bE->held)
            for (Py_ssize_t k = 0; k < n && bad < 0; k++)
                if (!isfinite(bE->p[i * n + k])) bad = m + n + i;
    }
    result = PyLong_FromSsize_t(bad);
done:
    release_all(bufs, 6);
    return result;
}

/*
 * outside(x, A, lo, up, lb, ub, tol) -> -1, or the index of the first entry of a QP answer outside its bounds
 *
 * k < n: lb[k] <= x[k] <= ub[k] fails; n + i: lo[i] <= (A x)[i] <= up[i] fails; each by more than
 * tol (1 + |value|) (NaN fails). A (m, n) with lo, up (m,) may be None (no rows).
 */
static PyObject *outside(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 7, "outside(x, A, lo, up, lb, ub, tol)") < 0) return NULL;
    Buf bufs[6], *const bx = bufs, *const bA = bufs + 1, *const blo = bufs + 2, *const bup = bufs + 3,
                 *const blb = bufs + 4, *const bub = bufs + 5;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    const double tol = PyFloat_AsDouble(args[6]);
    if (tol == -1.0 && PyErr_Occurred()) return NULL;
    if (get_buf(args[0], bx, 0, 0, 0, "x") < 0 || get_buf(args[1], bA, 0, 1, 0, "A") < 0 ||
        get_buf(args[2], blo, 0, 1, 0, "lo") < 0 || get_buf(args[3], bup, 0, 1, 0, "up") < 0 ||
        get_buf(args[4], blb, 0, 0, 0, "lb") < 0 || get_buf(args[5], bub, 0, 0, 0, "ub") < 0)
        goto done;
    const Py_ssize_t n = bx->len, m = bA->held ? blo->len : 0;
    if ((blb->len != n && size_error("lb", blb->len, n) < 0) || (bub->len != n && size_error("ub", bub->len, n) < 0) ||
        (bA->held && (bA->len != m * n || bup->len != m) && size_error("A and up", bA->len, m * n) < 0))
        goto done;
    Py_ssize_t bad = -1;
    for (Py_ssize_t k = 0; k < n && bad < 0; k++) {
        const double v = bx->p[k], t = tol * (1.0 + fabs(v));
        if (!(blb->p[k] - v <= t && v - bub->p[k] <= t)) bad = k;
    }
    for (Py_ssize_t i = 0; i < m && bad < 0; i++) {
        double v = 0.0;
        for (Py_ssize_t k = 0; k < n; k++) v += bA->p[i * n + k] * bx->p[k];
        const double t = tol * (1.0 + fabs(v));
        if (!(blo->p[i] - v <= t && v - bup->p[i] <= t)) bad = n + i;
    }
    result = PyLong_FromSsize_t(bad);
done:
    release_all(bufs, 6);
    return result;
}

/*
 * rotation_defect(R) -> float
 *
 * How far a row-major 3×3 float64 array is from a rotation: max over the entries of |RᵀR − I|, or +inf when an
 * entry is not finite or det R ≤ 0. FrameTask.set_target refuses a target rotation whose defect passes 1e-6 (and
 * then works out the message in Python); this costs a tenth of the same arithmetic on Python floats.
 */
static PyObject *rotation_defect(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 1, "rotation_defect(R)") < 0) return NULL;
    Buf b;
    if (get_buf(args[0], &b, 0, 0, 9, "R") < 0) {
        release_all(&b, 1);
        return NULL;
    }
    const double *R = b.p;
    double defect = 0.0, sum = 0.0;
    for (int i = 0; i < 9; i++) sum += R[i];
    if (!isfinite(sum)) defect = INFINITY;
    for (int j = 0; j < 3 && isfinite(defect); j++)
        for (int k = j; k < 3; k++) { /* (RᵀR)_jk = Σ_i R_ij R_ik */
            const double d = R[j] * R[k] + R[3 + j] * R[3 + k] + R[6 + j] * R[6 + k] - (j == k ? 1.0 : 0.0);
            if (fabs(d) > defect) defect = fabs(d);
        }
    const double det = R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
                       R[2] * (R[3] * R[7] - R[4] * R[6]);
    if (!(det > 0.0)) defect = INFINITY;
    release_all(&b, 1);
    return PyFloat_FromDouble(defect);
}

/*
 * compact_rows(A, lo, up, eq, slot, used, A_out, lo_out, up_out) -> 0, or -1 when the slots are full
 * qpik/solvers.py CompactRows: the rows of A (m, n) with a finite bound (or declared equalities, eq (m,) of 0/1, or
 * None) handed on in slots of A_out (cap, n), lo_out, up_out (cap,). slot (m,) holds each row's slot (-1: none) and
 * used (cap,) which slots are taken (0/1), both kept from call to call: a row that lost its bounds frees its slot
 * (zeroed, unbounded), one that gained them takes the first free slot, and every bounded row is copied in.
 */
static PyObject *compact_rows(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (check_nargs(nargs, 9, "compact_rows(A, lo, up, eq, slot, used, A_out, lo_out, up_out)") < 0) return NULL;
    Buf bufs[9], *const bA = bufs, *const bl = bufs + 1, *const bu = bufs + 2, *const be = bufs + 3,
                 *const bs = bufs + 4, *const bused = bufs + 5, *const bAo = bufs + 6, *const blo = bufs + 7,
                 *const buo = bufs + 8;
    memset(bufs, 0, sizeof bufs);
    PyObject *result = NULL;
    if (get_buf(args[0], bA, 0, 0, 0, "A") < 0 || get_buf(args[1], bl, 0, 0, 0, "lo") < 0 ||
        get_buf(args[2], bu, 0, 0, 0, "up") < 0 || get_buf(args[3], be, 0, 1, 0, "eq") < 0 ||
        get_buf(args[4], bs, 1, 0, 0, "slot") < 0 || get_buf(args[5], bused, 1, 0, 0, "used") < 0 ||
        get_buf(args[6], bAo, 1, 0, 0, "A_out") < 0 || get_buf(args[7], blo, 1, 0, 0, "lo_out") < 0 ||
        get_buf(args[8], buo, 1, 0, 0, "up_out") < 0)
        goto done;
    const Py_ssize_t m = bl->len, cap = blo->len, n = m ? bA->len / m : 0;
    if ((bA->len != m * n && size_error("A", bA->len, m * n) < 0) || (bu->len != m && size_error("up", bu->len, m) < 0) ||
        (be->held && be->len != m && size_error("eq", be->len, m) < 0) ||
        (bs->len != m && size_error("slot", bs->len, m) < 0) || (bused->len != cap && size_error("used", bused->len, cap) < 0) ||
        (bAo->len != cap * n && size_error("A_out", bAo->len, cap * n) < 0) ||
        (buo->len != cap && size_error("up_out", buo->len, cap) < 0))
        goto done;
    const double *A = bA->p, *lo = bl->p, *up = bu->p, *eq = be->p;
    double *slot = bs->p, *used = bused->p, *Ao = bAo->p, *loo = blo->p, *upo = buo->p;
    for (Py_ssize_t i = 0; i < m; i++) { /* rows that lost their bounds free their slots */
        const int bounded = up[i] < INFINITY || lo[i] > -INFINITY || (eq != NULL && eq[i] != 0.0);
        if (!bounded && slot[i] >= 0.0) {
            const Py_ssize_t s = (Py_ssize_t)slot[i];
            if (s >= cap) {
                PyErr_Format(PyExc_ValueError, "row %zd holds slot %zd of %zd", i, s, cap);
                goto done;
            }
            used[s] = 0.0;
            memset(Ao + s * n, 0, sizeof(double) * (size_t)n);
            loo[s] = -INFINITY;
            upo[s] = INFINITY;
            slot[i] = -1.0;
        }
    }
    Py_ssize_t free_at = 0;
    for (Py_ssize_t i = 0; i < m; i++) {
        const int bounded = up[i] < INFINITY || lo[i] > -INFINITY || (eq != NULL && eq[i] != 0.0);
        if (!bounded) continue;
        if (slot[i] < 0.0) {
            while (free_at < cap && used[free_at] != 0.0) free_at++;
            if (free_at == cap) {
                result = PyLong_FromLong(-1);
                goto done;
            }
            slot[i] = (double)free_at;
            used[free_at] = 1.0;
        }
        const Py_ssize_t s = (Py_ssize_t)slot[i];
        if (s >= cap) {
            PyErr_Format(PyExc_ValueError, "row %zd holds slot %zd of %zd", i, s, cap);
            goto done;
        }
        memcpy(Ao + s * n, A + i * n, sizeof(double) * (size_t)n);
        loo[s] = lo[i];
        upo[s] = up[i];
    }
    result = PyLong_FromLong(0);
done:
    release_all(bufs, 9);
    return result;
}

static PyMethodDef methods[] = {
    {"level_qp", (PyCFunction)(void (*)(void))level_qp, METH_FASTCALL,
     "level_qp(Et, bt, eps, E, f, G, up, active, lower, upper, x) -> 1 accepted, 0 rejected, -1 singular: a "
     "cascade level on a guessed active set, accepted when the KKT conditions hold."},
    {"ls_objective", (PyCFunction)(void (*)(void))ls_objective, METH_FASTCALL,
     "ls_objective(J, e, w, reg, pc, p, H, g) -> None: H = JᵀWJ + reg I, g = −JᵀWe − pc p into H, g."},
    {"box", (PyCFunction)(void (*)(void))box, METH_FASTCALL,
     "box(qmin, qmax, vdt, q, lower, upper, tol) -> outside: the intersected limit box into lower, upper."},
    {"pose_error", (PyCFunction)(void (*)(void))pose_error, METH_FASTCALL,
     "pose_error(p_target, R_target, p, R, e) -> None: e = [p_target − p ; log3(R_target Rᵀ)] into e (6,)."},
    {"nonfinite", (PyCFunction)(void (*)(void))nonfinite, METH_FASTCALL,
     "nonfinite(n, G, h, lower, upper, E, b) -> -1 or the index of the first row or box entry that is not finite."},
    {"outside", (PyCFunction)(void (*)(void))outside, METH_FASTCALL,
     "outside(x, A, lo, up, lb, ub, tol) -> -1 or the first entry of x or of A x outside its bounds by > tol (1 + |v|)."},
    {"residual_sq", (PyCFunction)(void (*)(void))residual_sq, METH_FASTCALL,
     "residual_sq(x, G, h, lower, upper, E, b, w) -> squared violations of G x <= h, the box and E x = b."},
    {"compact_rows", (PyCFunction)(void (*)(void))compact_rows, METH_FASTCALL,
     "compact_rows(A, lo, up, eq, slot, used, A_out, lo_out, up_out) -> 0, or -1 when full: the bounded rows of A "
     "kept in their slots of A_out (qpik/solvers.py CompactRows)."},
    {"rotation_defect", (PyCFunction)(void (*)(void))rotation_defect, METH_FASTCALL,
     "rotation_defect(R) -> max |RᵀR − I| of a row-major 3×3 array (+inf: not finite, or det R <= 0)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT,
                                    "_qp_kernel",
                                    "Compiled dense steps of the QP levels and the HQP cascade (see qpik/problem/).",
                                    -1,
                                    methods,
                                    NULL,
                                    NULL,
                                    NULL,
                                    NULL};

/* LAYOUT: the version of the functions above; qpik.kernels hands the kernel out only when it knows it. */
PyMODINIT_FUNC PyInit__qp_kernel(void) {
    PyObject *mod = PyModule_Create(&module);
    if (mod != NULL && PyModule_AddIntConstant(mod, "LAYOUT", 5) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
