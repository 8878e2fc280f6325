/* Compiled batched kernels for the decomposition's small dense linear algebra (pipeline.dynamics.kernels).
 *
 * numpy's batched LAPACK costs 2-8 us per small matrix and frame (workspace queries, copies, the
 * blocked drivers' set-up); the matrices here are at most a few dozen rows, where a plain loop is
 * several times faster. Every kernel works on a batch of C-contiguous float64 matrices given as
 * buffers (no numpy C API: nothing to rebuild against a numpy version), writes into output buffers
 * the Python wrapper allocates, and releases the GIL. Call it through the wrapper (kernels.py): it
 * checks shapes, types and contiguity and passes fresh outputs (this module checks the buffers'
 * lengths, not their element type, and assumes inputs and outputs do not overlap). Sums of squares
 * are not scaled: entries are assumed within ~1e-150..1e150 (the certificates decline frames
 * outside that range). The numpy path stays the reference, and tests/pipeline/dynamics/
 * test_kernels.py checks the agreement to rounding.
 *
 *   householder_qr  LAPACK's unblocked Householder QR (dgeqr2 + dorg2r, dlarfg's sign convention), so
 *                   Q and R are numpy's (np.linalg.qr) to rounding, signs included
 *   singular_values one-sided Jacobi (Hestenes): the singular values, descending, to high relative accuracy
 *   upper_inverse   the inverse of an upper-triangular matrix by back substitution
 *   gram_solve      X = N (N^T N)^-1 by the Cholesky factor of N^T N (NaN rows where it is not positive
 *                   definite)
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ---------------------------------------------------------------- Householder QR */

/* C <- (I - tau v v^T) C for the rows x cols block C (row stride ldc) and v = (1, v[ldv], v[2 ldv], ...) (its
 * first entry taken as 1): w = C^T v, then C -= tau v w^T, both row by row (contiguous, vectorized). w: cols work. */
static void reflect(double *restrict C, Py_ssize_t ldc, Py_ssize_t rows, Py_ssize_t cols, const double *restrict v, Py_ssize_t ldv,
                    double tau, double *restrict w) {
    for (Py_ssize_t c = 0; c < cols; c++) w[c] = C[c];
    for (Py_ssize_t r = 1; r < rows; r++) {
        const double vr = v[r * ldv];
        const double *Cr = C + r * ldc;
        for (Py_ssize_t c = 0; c < cols; c++) w[c] += vr * Cr[c];
    }
    for (Py_ssize_t c = 0; c < cols; c++) w[c] *= tau;
    for (Py_ssize_t c = 0; c < cols; c++) C[c] -= w[c];
    for (Py_ssize_t r = 1; r < rows; r++) {
        const double vr = v[r * ldv];
        double *Cr = C + r * ldc;
        for (Py_ssize_t c = 0; c < cols; c++) Cr[c] -= vr * w[c];
    }
}

/* X (cols x rows) = A^T for A (rows x cols), both row-major: J_C (m x n) in, the J_C^T that is factored out. */
static void transpose(const double *restrict A, Py_ssize_t rows, Py_ssize_t cols, double *restrict X) {
    for (Py_ssize_t r = 0; r < rows; r++)
        for (Py_ssize_t c = 0; c < cols; c++) X[c * rows + r] = A[r * cols + c];
}

/* Step i of a Householder QR of the columns of W (n x m, row-major) in place: the reflector H_i (dlarfg's
 * convention) that zeroes column c below row i, applied to the rows i.. of the columns from `from` (the others, and
 * column c itself, are not touched: c is set to R's column exactly); its vector stored in the column (stride ldv) v
 * (zeros above row i, 1 at i). Returns tau. wv: n work, w: m work. */
static double column_step(double *restrict W, Py_ssize_t n, Py_ssize_t m, Py_ssize_t i, Py_ssize_t c, Py_ssize_t from,
                          double *restrict v, Py_ssize_t ldv, double *restrict wv, double *restrict w) {
    double alpha = W[i * m + c], xnorm2 = 0.0, t = 0.0, beta = alpha;
    for (Py_ssize_t r = i + 1; r < n; r++) wv[r] = W[r * m + c], xnorm2 += wv[r] * wv[r];
    wv[i] = 1.0;
    if (xnorm2 != 0.0) { /* NaN too: it propagates */
        beta = -copysign(hypot(alpha, sqrt(xnorm2)), alpha);
        double scal = 1.0 / (alpha - beta);
        t = (beta - alpha) / beta;
        for (Py_ssize_t r = i + 1; r < n; r++) wv[r] *= scal;
        if (from < m) reflect(W + i * m + from, m, n - i, m - from, wv + i, 1, t, w);
    }
    W[i * m + c] = beta;
    for (Py_ssize_t r = i + 1; r < n; r++) W[r * m + c] = 0.0;
    for (Py_ssize_t r = 0; r < n; r++) v[r * ldv] = r < i ? 0.0 : wv[r];
    return t;
}

/* One n x k matrix (n >= k), row-major A; W (n*k), tau (k) and wv (max(n, k)) work; Q (n x qc, qc = n or k), R
 * (k x k). */
static void qr_one(const double *restrict A, Py_ssize_t n, Py_ssize_t k, Py_ssize_t qc, double *restrict W,
                   double *restrict tau, double *restrict wv, double *restrict Q, double *restrict R) {
    memcpy(W, A, (size_t)(n * k) * sizeof(double));
    for (Py_ssize_t i = 0; i < k; i++) {
        /* dlarfg: H = I - tau v v^T with v = (1, x / (alpha - beta)), H [alpha; x] = [beta; 0] */
        double alpha = W[i * k + i], xnorm2 = 0.0;
        for (Py_ssize_t r = i + 1; r < n; r++) xnorm2 += W[r * k + i] * W[r * k + i];
        if (xnorm2 == 0.0) {
            tau[i] = 0.0;
        } else {
            double beta = -copysign(hypot(alpha, sqrt(xnorm2)), alpha);
            double scal = 1.0 / (alpha - beta);
            tau[i] = (beta - alpha) / beta;
            for (Py_ssize_t r = i + 1; r < n; r++) W[r * k + i] *= scal;
            W[i * k + i] = beta;
        }
        if (tau[i] != 0.0 && i + 1 < k) /* H applied to the columns right of i */
            reflect(W + i * k + i + 1, k, n - i, k - i - 1, W + i * k + i, k, tau[i], wv);
    }
    for (Py_ssize_t i = 0; i < k; i++)
        for (Py_ssize_t c = 0; c < k; c++) R[i * k + c] = c >= i ? W[i * k + c] : 0.0;
    /* dorg2r: Q = H_0 ... H_{k-1} [I; 0], its first qc columns */
    for (Py_ssize_t r = 0; r < n; r++)
        for (Py_ssize_t c = k; c < qc; c++) Q[r * qc + c] = r == c ? 1.0 : 0.0;
    for (Py_ssize_t i = k - 1; i >= 0; i--) {
        if (i < qc - 1 && tau[i] != 0.0)
            reflect(Q + i * qc + i + 1, qc, n - i, qc - i - 1, W + i * k + i, k, tau[i], wv);
        for (Py_ssize_t r = i + 1; r < n; r++) Q[r * qc + i] = -tau[i] * W[r * k + i];
        Q[i * qc + i] = 1.0 - tau[i];
        for (Py_ssize_t r = 0; r < i; r++) Q[r * qc + i] = 0.0;
    }
}

/* ---------------------------------------------------------------- singular values */

static int cmp_desc(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x < y) - (x > y);
}

/* One p x q matrix, row-major A; X (p*q) work; s (min(p, q)) out, descending. Returns 0, or 1 if the sweeps did
 * not converge (s is then NaN). The columns of X are those of A (p >= q) or of A^T (p < q). */
static int sv_one(const double *restrict A, Py_ssize_t p, Py_ssize_t q, double *restrict X, double *restrict s) {
    Py_ssize_t nc = p >= q ? q : p, len = p >= q ? p : q;
    /* X: nc columns of length len, each contiguous */
    for (Py_ssize_t j = 0; j < nc; j++)
        for (Py_ssize_t r = 0; r < len; r++) X[j * len + r] = p >= q ? A[r * q + j] : A[j * q + r];
    const double tol = (double)len * DBL_EPSILON;
    int converged = 0;
    for (int sweep = 0; sweep < 80 && !converged; sweep++) {
        converged = 1;
        for (Py_ssize_t a = 0; a < nc - 1; a++) {
            double *xa = X + a * len;
            for (Py_ssize_t b = a + 1; b < nc; b++) {
                double *xb = X + b * len;
                double al = 0.0, be = 0.0, ga = 0.0;
#pragma omp simd reduction(+ : al, be, ga)
                for (Py_ssize_t r = 0; r < len; r++) {
                    al += xa[r] * xa[r];
                    be += xb[r] * xb[r];
                    ga += xa[r] * xb[r];
                }
                if (ga == 0.0 || fabs(ga) <= tol * sqrt(al) * sqrt(be)) continue;
                converged = 0;
                double zeta = (be - al) / (2.0 * ga);
                double t = (zeta >= 0.0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double c = 1.0 / sqrt(1.0 + t * t), sn = c * t;
                for (Py_ssize_t r = 0; r < len; r++) {
                    double u = xa[r], w = xb[r];
                    xa[r] = c * u - sn * w;
                    xb[r] = sn * u + c * w;
                }
            }
        }
    }
    for (Py_ssize_t j = 0; j < nc; j++) {
        double n2 = 0.0;
        for (Py_ssize_t r = 0; r < len; r++) n2 += X[j * len + r] * X[j * len + r];
        s[j] = converged ? sqrt(n2) : NAN;
    }
    if (nc > 1) qsort(s, (size_t)nc, sizeof(double), cmp_desc);
    return !converged;
}

/* ---------------------------------------------------------------- triangular inverse, Gram solve */

/* U (k x k) upper triangular -> X = U^-1 (upper), row-major. */
static void upper_inv_one(const double *restrict U, Py_ssize_t k, double *restrict X) {
    for (Py_ssize_t i = 0; i < k * k; i++) X[i] = 0.0;
    for (Py_ssize_t c = 0; c < k; c++) { /* column c of X: U x = e_c, x_r = 0 for r > c */
        X[c * k + c] = 1.0 / U[c * k + c];
        for (Py_ssize_t r = c - 1; r >= 0; r--) {
            double s = 0.0;
            for (Py_ssize_t j = r + 1; j <= c; j++) s += U[r * k + j] * X[j * k + c];
            X[r * k + c] = -s / U[r * k + r];
        }
    }
}

/* N (n x r) -> X = N (N^T N)^-1 (n x r); L (r*r) and Y (r*n) work. Returns 1 (X NaN) where N^T N is not positive
 * definite. Loops run along rows (contiguous, vectorized): N^T N as a sum of outer products of N's rows, the solves
 * on all n right-hand sides at once, Y = X^T. */
static int gram_one(const double *restrict N, Py_ssize_t n, Py_ssize_t r, double *restrict L, double *restrict Y,
                    double *restrict X) {
    for (Py_ssize_t i = 0; i < r * r; i++) L[i] = 0.0;
    for (Py_ssize_t t = 0; t < n; t++) {
        const double *Nt = N + t * r;
        for (Py_ssize_t i = 0; i < r; i++) {
            const double a = Nt[i];
            double *Li = L + i * r;
            for (Py_ssize_t j = 0; j <= i; j++) Li[j] += a * Nt[j];
        }
    }
    for (Py_ssize_t j = 0; j < r; j++) { /* Cholesky, in place: L L^T = N^T N */
        double d = L[j * r + j];
        for (Py_ssize_t t = 0; t < j; t++) d -= L[j * r + t] * L[j * r + t];
        if (!(d > 0.0) || !isfinite(d)) {
            for (Py_ssize_t i = 0; i < n * r; i++) X[i] = NAN;
            return 1;
        }
        d = sqrt(d);
        L[j * r + j] = d;
        for (Py_ssize_t i = j + 1; i < r; i++) {
            double s = L[i * r + j];
            for (Py_ssize_t t = 0; t < j; t++) s -= L[i * r + t] * L[j * r + t];
            L[i * r + j] = s / d;
        }
    }
    for (Py_ssize_t i = 0; i < r; i++) /* Y = N^T */
        for (Py_ssize_t t = 0; t < n; t++) Y[i * n + t] = N[t * r + i];
    for (Py_ssize_t i = 0; i < r; i++) { /* L Y' = Y */
        double *Yi = Y + i * n;
        for (Py_ssize_t j = 0; j < i; j++) {
            const double l = L[i * r + j];
            const double *Yj = Y + j * n;
            for (Py_ssize_t t = 0; t < n; t++) Yi[t] -= l * Yj[t];
        }
        const double d = 1.0 / L[i * r + i];
        for (Py_ssize_t t = 0; t < n; t++) Yi[t] *= d;
    }
    for (Py_ssize_t i = r - 1; i >= 0; i--) { /* L^T X^T = Y' */
        double *Yi = Y + i * n;
        for (Py_ssize_t j = i + 1; j < r; j++) {
            const double l = L[j * r + i];
            const double *Yj = Y + j * n;
            for (Py_ssize_t t = 0; t < n; t++) Yi[t] -= l * Yj[t];
        }
        const double d = 1.0 / L[i * r + i];
        for (Py_ssize_t t = 0; t < n; t++) Yi[t] *= d;
    }
    for (Py_ssize_t t = 0; t < n; t++)
        for (Py_ssize_t i = 0; i < r; i++) X[t * r + i] = Y[i * n + t];
    return 0;
}

/* ---------------------------------------------------------------- a group's factorization and projector */

/* One frame of a group of pipeline.dynamics.grouped: J (m x n), whose J_C^T = JT (n x m) has the k columns sel (ascending) factored by one
 * Householder QR (numpy's Q, n x n); C = B^T JT (k x m); e2 (m) the squared column norms of E = JT - B C; R_C (k x k)
 * with C^T = Q_C R_C (k == m: Q_C = I, R_C = C^T), Ri = R_C^-1 (NaN where R_C is singular), Cpinv = Q_C R_C^-T (m x
 * k). work: n m + n k + 2 (n + m) + 2 max(n, m) k + max(n, m, k k) doubles. */
static void group_qr_one(const double *restrict J, Py_ssize_t n, Py_ssize_t m, const long long *sel, Py_ssize_t k, double *Q,
                         double *C, double *e2, double *Rc, double *Ri, double *Cpinv, double *work) {
    Py_ssize_t big = n > m ? n : m;
    double *W = work, *V = W + n * m, *tau = V + n * k, *wv = tau + n + m, *Ct = wv + n + m, *Qc = Ct + big * k,
           *R = Qc + big * k;
    /* dgeqr2 on the columns sel, in order, each reflector applied to every column: W <- H_{k-1} ... H_0 J_C^T, so
     * that C = B^T J_C^T is W's first k rows and E's column norms are those of its other rows */
    transpose(J, m, n, W);
    for (Py_ssize_t i = 0; i < k; i++) {
        const Py_ssize_t c = (Py_ssize_t)sel[i];
        tau[i] = column_step(W, n, m, i, c, 0, V + i, k, wv, R);
    }
    for (Py_ssize_t i = 0; i < k * m; i++) C[i] = W[i];
    for (Py_ssize_t j = 0; j < m; j++) e2[j] = 0.0;
    for (Py_ssize_t r = k; r < n; r++)
        for (Py_ssize_t j = 0; j < m; j++) e2[j] += W[r * m + j] * W[r * m + j];
    for (Py_ssize_t r = 0; r < n; r++) /* Q = H_0 ... H_{k-1} (dorg2r's order) */
        for (Py_ssize_t q = 0; q < n; q++) Q[r * n + q] = r == q ? 1.0 : 0.0;
    for (Py_ssize_t i = k - 1; i >= 0; i--)
        if (tau[i] != 0.0) reflect(Q + i * n + i, n, n - i, n - i, V + i * k + i, k, tau[i], wv);
    int singular = 0;
    if (k == m) { /* R_C = C^T (lower triangular); R_C^-1 = (C^-1)^T; C^+ = C^-1 */
        for (Py_ssize_t i = 0; i < k; i++)
            for (Py_ssize_t j = 0; j < k; j++) Rc[i * k + j] = C[j * m + i];
        for (Py_ssize_t i = 0; i < k; i++) singular |= !(C[i * m + i] != 0.0) || !isfinite(C[i * m + i]);
        if (!singular) {
            upper_inv_one(C, k, Cpinv); /* C is k x k here (m == k) */
            for (Py_ssize_t i = 0; i < k; i++)
                for (Py_ssize_t j = 0; j < k; j++) Ri[i * k + j] = Cpinv[j * k + i];
        }
    } else {
        for (Py_ssize_t j = 0; j < m; j++)
            for (Py_ssize_t i = 0; i < k; i++) Ct[j * k + i] = C[i * m + j];
        qr_one(Ct, m, k, k, W, tau, wv, Qc, Rc);
        for (Py_ssize_t i = 0; i < k; i++) singular |= !(Rc[i * k + i] != 0.0) || !isfinite(Rc[i * k + i]);
        if (!singular) {
            upper_inv_one(Rc, k, Ri);
            for (Py_ssize_t j = 0; j < m; j++) /* Cpinv = Q_C Ri^T */
                for (Py_ssize_t i = 0; i < k; i++) {
                    double s = 0.0;
                    for (Py_ssize_t t = i; t < k; t++) s += Qc[j * k + t] * Ri[i * k + t];
                    Cpinv[j * k + i] = s;
                }
        }
    }
    if (singular) {
        for (Py_ssize_t i = 0; i < k * k; i++) Ri[i] = NAN;
        for (Py_ssize_t i = 0; i < m * k; i++) Cpinv[i] = NAN;
    }
}

/* The unweighted projector of a null-space basis N (nv x r, orthonormal columns), r <= n = nv - 6: mu (min(6, r))
 * the singular values of its 6 base rows, descending; P = N_j (N_j^T N_j)^-1 N^T (n x nv) with N_j its joint rows
 * (NaN where N_j^T N_j is not positive definite). work: 6 r + r r + r n + n r doubles. Returns 1 on NaN. */
static int projector_one(const double *N, Py_ssize_t nv, Py_ssize_t r, double *mu, double *P, double *work) {
    Py_ssize_t n = nv - 6;
    double *Xs = work, *L = Xs + 6 * r, *Y = L + r * r, *X = Y + r * n;
    int bad = sv_one(N, 6, r, Xs, mu);
    bad |= gram_one(N + 6 * r, n, r, L, Y, X);
    for (Py_ssize_t i = 0; i < n; i++) { /* P = X N^T: P[i][c] = sum_t X[i][t] N[c][t] */
        const double *Xi = X + i * r;
        for (Py_ssize_t c = 0; c < nv; c++) {
            const double *Nc = N + c * r;
            double s = 0.0;
            for (Py_ssize_t t = 0; t < r; t++) s += Xi[t] * Nc[t];
            P[i * nv + c] = s;
        }
    }
    return bad;
}

/* ---------------------------------------------------------------- the contacts' rank-revealing QR */

/* One J_C, J (m x n) row-major, and its J_C^T = JT (n x m): Householder QR with column pivoting (the unpicked column of largest residual
 * norm first) while a residual is above rtol ||J||_F, k steps: J_C^T[:, sel] = Q [R; 0], and for every column
 * J_C^T = B C + E with B = Q[:, :k] and C (p x m, rows from k zero) the first k rows of Q^T J_C^T; e2 (m) the squared
 * column norms of E (the rows from k of Q^T J_C^T); sel (m) the picks in order (then -1); Q (n x n) complete; C^T =
 * Q_C R_C (Householder) and Cpinv = Q_C R_C^-T = C^+ (m x p, columns from k zero); smin = 1 / ||R_C^-1||_F (<= s_k(C)),
 * 0 if R_C is singular. Returns k. work: 2 n m + 2 (n + m) + 4 m^2 + 3 m + 2 doubles (see the caller). */
static Py_ssize_t contact_qr_one(const double *restrict J, Py_ssize_t n, Py_ssize_t m, double rtol, long long *sel,
                                 double *Q, double *C, double *e2, double *smin, double *Cpinv, double *work) {
    Py_ssize_t p = n < m ? n : m, k = 0;
    double *W = work, *V = W + n * m, *tau = V + n * m, *wv = tau + n + m, *Ct = wv + n + m, *Qc = Ct + m * m,
           *Rc = Qc + m * m, *Ri = Rc + m * m, *nrm = Ri + m * m, *ref = nrm + m;
    Py_ssize_t *perm = (Py_ssize_t *)Ct; /* the column at each position (Ct is free until the end) */
    double jf2 = 0.0;
    for (Py_ssize_t i = 0; i < n * m; i++) jf2 += J[i] * J[i];
    transpose(J, m, n, W);
    for (Py_ssize_t j = 0; j < m; j++) sel[j] = -1, perm[j] = j, nrm[j] = 0.0;
    for (Py_ssize_t r = 0; r < n; r++) /* row by row: independent across columns, vectorized */
        for (Py_ssize_t j = 0; j < m; j++) nrm[j] += W[r * m + j] * W[r * m + j];
    for (Py_ssize_t j = 0; j < m; j++) ref[j] = nrm[j];
    const double stop2 = rtol * rtol * jf2;
    /* dgeqp3's scheme: W <- H_{k-1} ... H_0 J_C^T with the columns swapped so that the picked ones come first; nrm:
     * the squared norms of the rows k.. of the columns k.., downdated, and recomputed where the downdate lost more
     * than 4 digits (ref: the value at the last recomputation) */
    while (k < p && jf2 > 0.0) {
        Py_ssize_t best = k;
        for (Py_ssize_t j = k + 1; j < m; j++)
            if (nrm[j] > nrm[best]) best = j;
        if (!(nrm[best] > stop2)) break;
        if (best != k) {
            for (Py_ssize_t r = 0; r < n; r++) {
                double t = W[r * m + k];
                W[r * m + k] = W[r * m + best];
                W[r * m + best] = t;
            }
            Py_ssize_t tp = perm[k];
            perm[k] = perm[best], perm[best] = tp;
            double tn = nrm[k];
            nrm[k] = nrm[best], nrm[best] = tn;
            tn = ref[k];
            ref[k] = ref[best], ref[best] = tn;
        }
        tau[k] = column_step(W, n, m, k, k, k + 1, V + k, p, wv, Qc);
        for (Py_ssize_t j = k + 1; j < m; j++) { /* the row k leaves the residuals */
            nrm[j] -= W[k * m + j] * W[k * m + j];
            if (!(nrm[j] > 1e-4 * ref[j])) {
                double s2 = 0.0;
                for (Py_ssize_t r = k + 1; r < n; r++) s2 += W[r * m + j] * W[r * m + j];
                nrm[j] = ref[j] = s2;
            }
        }
        k++;
    }
    for (Py_ssize_t j = 0; j < m; j++) nrm[j] = 0.0; /* e2, exactly: the rows k.. of the columns k.. */
    for (Py_ssize_t r = k; r < n; r++)
        for (Py_ssize_t j = k; j < m; j++) nrm[j] += W[r * m + j] * W[r * m + j];
    for (Py_ssize_t j = 0; j < m; j++) e2[perm[j]] = nrm[j];
    for (Py_ssize_t i = 0; i < k; i++) sel[i] = perm[i];
    for (Py_ssize_t i = 0; i < p * m; i++) C[i] = 0.0;
    for (Py_ssize_t i = 0; i < k; i++)
        for (Py_ssize_t j = 0; j < m; j++) C[i * m + perm[j]] = W[i * m + j];
    for (Py_ssize_t i = 0; i < m * p; i++) Cpinv[i] = 0.0;
    /* Q = H_0 ... H_{k-1}, accumulated backwards on the identity (dorg2r's order) */
    for (Py_ssize_t r = 0; r < n; r++)
        for (Py_ssize_t q = 0; q < n; q++) Q[r * n + q] = r == q ? 1.0 : 0.0;
    for (Py_ssize_t i = k - 1; i >= 0; i--)
        if (tau[i] != 0.0) reflect(Q + i * n + i, n, n - i, n - i, V + i * p + i, p, tau[i], wv);
    if (k == 0) {
        *smin = 0.0;
        return 0;
    }
    for (Py_ssize_t j = 0; j < m; j++) /* C^T (m x k) */
        for (Py_ssize_t i = 0; i < k; i++) Ct[j * k + i] = C[i * m + j];
    qr_one(Ct, m, k, k, W, tau, wv, Qc, Rc);
    int singular = 0;
    for (Py_ssize_t i = 0; i < k; i++) singular |= !(Rc[i * k + i] != 0.0) || !isfinite(Rc[i * k + i]);
    if (singular) {
        *smin = 0.0;
        for (Py_ssize_t i = 0; i < m * p; i++) Cpinv[i] = NAN;
        return k;
    }
    upper_inv_one(Rc, k, Ri);
    double f2 = 0.0;
    for (Py_ssize_t i = 0; i < k * k; i++) f2 += Ri[i] * Ri[i];
    *smin = 1.0 / sqrt(f2);
    for (Py_ssize_t j = 0; j < m; j++) /* Cpinv = Q_C Ri^T: Cpinv[j][i] = sum_t Qc[j][t] Ri[i][t] */
        for (Py_ssize_t i = 0; i < k; i++) {
            double s = 0.0;
            for (Py_ssize_t t = i; t < k; t++) s += Qc[j * k + t] * Ri[i * k + t];
            Cpinv[j * p + i] = s;
        }
    return k;
}

/* ---------------------------------------------------------------- Python entry points */

/* a * b * c, or -1 if a factor is negative or the product (in bytes of doubles) overflows */
static Py_ssize_t prod3(Py_ssize_t a, Py_ssize_t b, Py_ssize_t c) {
    Py_ssize_t ab, abc;
    if (a < 0 || b < 0 || c < 0 || __builtin_mul_overflow(a, b, &ab) || __builtin_mul_overflow(ab, c, &abc) ||
        abc > PY_SSIZE_T_MAX / (Py_ssize_t)sizeof(double))
        return -1;
    return abc;
}

static int need(Py_buffer *b, Py_ssize_t count, const char *what) {
    if (count < 0) {
        PyErr_Format(PyExc_ValueError, "%s: dimensions out of range", what);
        return 0;
    }
    if (b->len != count * (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_ValueError, "%s: buffer of %zd bytes, expected %zd", what, b->len,
                     count * (Py_ssize_t)sizeof(double));
        return 0;
    }
    return 1;
}

static PyObject *py_householder_qr(PyObject *self, PyObject *args) {
    Py_buffer a, q, r;
    Py_ssize_t G, n, k, qc;
    if (!PyArg_ParseTuple(args, "y*nnnnw*w*", &a, &G, &n, &k, &qc, &q, &r)) return NULL;
    PyObject *out = NULL;
    double *work = NULL;
    if (G < 0 || k < 0 || n < k || (qc != n && qc != k)) {
        PyErr_SetString(PyExc_ValueError, "householder_qr: needs n >= k >= 0 and qc in (n, k)");
    } else if (need(&a, prod3(G, n, k), "A") && need(&q, prod3(G, n, qc), "Q") && need(&r, prod3(G, k, k), "R")) {
        work = (double *)malloc(G ? (size_t)(n * k + k + n + 1) * sizeof(double) : sizeof(double));
        if (!work) {
            PyErr_NoMemory();
        } else {
            const double *A = (const double *)a.buf;
            double *Q = (double *)q.buf, *R = (double *)r.buf;
            Py_BEGIN_ALLOW_THREADS
            for (Py_ssize_t g = 0; g < G; g++)
                qr_one(A + g * n * k, n, k, qc, work, work + n * k, work + n * k + k, Q + g * n * qc,
                       R + g * k * k);
            Py_END_ALLOW_THREADS
            out = Py_NewRef(Py_None);
        }
    }
    free(work);
    PyBuffer_Release(&a);
    PyBuffer_Release(&q);
    PyBuffer_Release(&r);
    return out;
}

static PyObject *py_singular_values(PyObject *self, PyObject *args) {
    Py_buffer a, s;
    Py_ssize_t G, p, q;
    if (!PyArg_ParseTuple(args, "y*nnnw*", &a, &G, &p, &q, &s)) return NULL;
    PyObject *out = NULL;
    double *work = NULL;
    Py_ssize_t nc = p < q ? p : q;
    if (G < 0 || p < 0 || q < 0) {
        PyErr_SetString(PyExc_ValueError, "singular_values: negative dimension");
    } else if (need(&a, prod3(G, p, q), "A") && need(&s, prod3(G, nc, 1), "s")) {
        work = (double *)malloc(G ? (size_t)(p * q + 1) * sizeof(double) : sizeof(double));
        if (!work) {
            PyErr_NoMemory();
        } else {
            const double *A = (const double *)a.buf;
            double *S = (double *)s.buf;
            Py_ssize_t failed = 0;
            Py_BEGIN_ALLOW_THREADS
            for (Py_ssize_t g = 0; g < G; g++) failed += sv_one(A + g * p * q, p, q, work, S + g * nc);
            Py_END_ALLOW_THREADS
            out = PyLong_FromSsize_t(failed);
        }
    }
    free(work);
    PyBuffer_Release(&a);
    PyBuffer_Release(&s);
    return out;
}

static PyObject *py_upper_inverse(PyObject *self, PyObject *args) {
    Py_buffer u, x;
    Py_ssize_t G, k;
    if (!PyArg_ParseTuple(args, "y*nnw*", &u, &G, &k, &x)) return NULL;
    PyObject *out = NULL;
    if (G < 0 || k < 0) {
        PyErr_SetString(PyExc_ValueError, "upper_inverse: negative dimension");
    } else if (need(&u, prod3(G, k, k), "U") && need(&x, prod3(G, k, k), "X")) {
        const double *U = (const double *)u.buf;
        double *X = (double *)x.buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t g = 0; g < G; g++) upper_inv_one(U + g * k * k, k, X + g * k * k);
        Py_END_ALLOW_THREADS
        out = Py_NewRef(Py_None);
    }
    PyBuffer_Release(&u);
    PyBuffer_Release(&x);
    return out;
}

static PyObject *py_gram_solve(PyObject *self, PyObject *args) {
    Py_buffer a, x;
    Py_ssize_t G, n, r;
    if (!PyArg_ParseTuple(args, "y*nnnw*", &a, &G, &n, &r, &x)) return NULL;
    PyObject *out = NULL;
    double *work = NULL;
    if (G < 0 || n < 0 || r < 0) {
        PyErr_SetString(PyExc_ValueError, "gram_solve: negative dimension");
    } else if (need(&a, prod3(G, n, r), "N") && need(&x, prod3(G, n, r), "X")) {
        work = (double *)malloc(G ? (size_t)(r * r + r * n + 1) * sizeof(double) : sizeof(double));
        if (!work) {
            PyErr_NoMemory();
        } else {
            const double *N = (const double *)a.buf;
            double *X = (double *)x.buf;
            Py_ssize_t failed = 0;
            Py_BEGIN_ALLOW_THREADS
            for (Py_ssize_t g = 0; g < G; g++) failed += gram_one(N + g * n * r, n, r, work, work + r * r, X + g * n * r);
            Py_END_ALLOW_THREADS
            out = PyLong_FromSsize_t(failed);
        }
    }
    free(work);
    PyBuffer_Release(&a);
    PyBuffer_Release(&x);
    return out;
}

static PyObject *py_contact_qr(PyObject *self, PyObject *args) {
    Py_buffer a, kb, sb, qb, cb, eb, mb, pb;
    Py_ssize_t G, n, m;
    double rtol;
    if (!PyArg_ParseTuple(args, "y*nnndw*w*w*w*w*w*w*", &a, &G, &n, &m, &rtol, &kb, &sb, &qb, &cb, &eb, &mb, &pb))
        return NULL;
    PyObject *out = NULL;
    double *work = NULL;
    Py_ssize_t p = n < m ? n : m;
    if (G < 0 || n < 1 || m < 0) {
        PyErr_SetString(PyExc_ValueError, "contact_qr: needs n >= 1, m >= 0");
    } else if (kb.len != G * (Py_ssize_t)sizeof(long long) || sb.len != G * m * (Py_ssize_t)sizeof(long long)) {
        PyErr_SetString(PyExc_ValueError, "contact_qr: k and sel must be int64 buffers of G and G*m entries");
    } else if (need(&a, prod3(G, n, m), "J") && need(&qb, prod3(G, n, n), "Q") && need(&cb, prod3(G, p, m), "C") &&
               need(&eb, prod3(G, m, 1), "e2") && need(&mb, prod3(G, 1, 1), "smin") &&
               need(&pb, prod3(G, m, p), "Cpinv")) {
        Py_ssize_t mm = m > 0 ? m : 1;
        work = (double *)malloc(G ? (size_t)(2 * n * m + 2 * (n + mm) + 4 * mm * mm + 3 * mm + 2) * sizeof(double)
                                  : sizeof(double));
        if (!work) {
            PyErr_NoMemory();
        } else {
            const double *J = (const double *)a.buf;
            long long *K = (long long *)kb.buf, *S = (long long *)sb.buf;
            double *Q = (double *)qb.buf, *Cm = (double *)cb.buf, *E = (double *)eb.buf, *Sm = (double *)mb.buf,
                   *P = (double *)pb.buf;
            Py_BEGIN_ALLOW_THREADS
            for (Py_ssize_t g = 0; g < G; g++)
                K[g] = (long long)contact_qr_one(J + g * n * m, n, m, rtol, S + g * m, Q + g * n * n, Cm + g * p * m,
                                                 E + g * m, Sm + g, P + g * m * p, work);
            Py_END_ALLOW_THREADS
            out = Py_NewRef(Py_None);
        }
    }
    free(work);
    Py_buffer *all[] = {&a, &kb, &sb, &qb, &cb, &eb, &mb, &pb};
    for (int i = 0; i < 8; i++) PyBuffer_Release(all[i]);
    return out;
}

static PyObject *py_group_qr(PyObject *self, PyObject *args) {
    Py_buffer a, sb, qb, cb, eb, rb, ib, pb;
    Py_ssize_t G, n, m, k;
    if (!PyArg_ParseTuple(args, "y*nnny*nw*w*w*w*w*w*", &a, &G, &n, &m, &sb, &k, &qb, &cb, &eb, &rb, &ib, &pb))
        return NULL;
    PyObject *out = NULL;
    double *work = NULL;
    if (G < 0 || k < 1 || k > m || k > n) {
        PyErr_SetString(PyExc_ValueError, "group_qr: needs 1 <= k <= min(n, m)");
    } else if (sb.len != k * (Py_ssize_t)sizeof(long long)) {
        PyErr_SetString(PyExc_ValueError, "group_qr: sel must be an int64 buffer of k entries");
    } else if (need(&a, prod3(G, n, m), "J") && need(&qb, prod3(G, n, n), "Q") && need(&cb, prod3(G, k, m), "C") &&
               need(&eb, prod3(G, m, 1), "e2") && need(&rb, prod3(G, k, k), "R_C") &&
               need(&ib, prod3(G, k, k), "R_C^-1") && need(&pb, prod3(G, m, k), "C^+")) {
        /* a copy, validated and then used: the caller's array could change while the GIL is released */
        long long *sel = (long long *)malloc((size_t)k * sizeof(long long));
        int ok = sel != NULL;
        if (ok) memcpy(sel, sb.buf, (size_t)k * sizeof(long long));
        for (Py_ssize_t i = 0; ok && i < k; i++) ok &= sel[i] >= 0 && sel[i] < m && (i == 0 || sel[i] > sel[i - 1]);
        if (!sel) {
            PyErr_NoMemory();
        } else if (!ok) {
            PyErr_SetString(PyExc_ValueError, "group_qr: sel must be ascending column indices");
        } else {
            Py_ssize_t big = n > m ? n : m;
            work = (double *)malloc(G ? (size_t)(n * m + n * k + 2 * (n + m) + 2 * big * k + big + k * k + 1) *
                                            sizeof(double)
                                      : sizeof(double));
            if (!work) {
                PyErr_NoMemory();
            } else {
                const double *J = (const double *)a.buf;
                double *Q = (double *)qb.buf, *Cm = (double *)cb.buf, *E = (double *)eb.buf, *R = (double *)rb.buf,
                       *Ri = (double *)ib.buf, *P = (double *)pb.buf;
                Py_BEGIN_ALLOW_THREADS
                for (Py_ssize_t g = 0; g < G; g++)
                    group_qr_one(J + g * n * m, n, m, sel, k, Q + g * n * n, Cm + g * k * m, E + g * m, R + g * k * k,
                                 Ri + g * k * k, P + g * m * k, work);
                Py_END_ALLOW_THREADS
                out = Py_NewRef(Py_None);
            }
        }
        free(sel);
    }
    free(work);
    Py_buffer *all[] = {&a, &sb, &qb, &cb, &eb, &rb, &ib, &pb};
    for (int i = 0; i < 8; i++) PyBuffer_Release(all[i]);
    return out;
}

static PyObject *py_projector(PyObject *self, PyObject *args) {
    Py_buffer a, mb, pb;
    Py_ssize_t G, nv, r;
    if (!PyArg_ParseTuple(args, "y*nnnw*w*", &a, &G, &nv, &r, &mb, &pb)) return NULL;
    PyObject *out = NULL;
    double *work = NULL;
    Py_ssize_t n = nv - 6, r6 = r < 6 ? r : 6;
    if (G < 0 || r < 1 || r > n) {
        PyErr_SetString(PyExc_ValueError, "projector: needs 1 <= r <= nv - 6");
    } else if (need(&a, prod3(G, nv, r), "N") && need(&mb, prod3(G, r6, 1), "mu") &&
               need(&pb, prod3(G, n, nv), "P")) {
        work = (double *)malloc(G ? (size_t)(6 * r + r * r + 2 * r * n + 1) * sizeof(double) : sizeof(double));
        if (!work) {
            PyErr_NoMemory();
        } else {
            const double *N = (const double *)a.buf;
            double *Mu = (double *)mb.buf, *P = (double *)pb.buf;
            Py_ssize_t failed = 0;
            Py_BEGIN_ALLOW_THREADS
            for (Py_ssize_t g = 0; g < G; g++) failed += projector_one(N + g * nv * r, nv, r, Mu + g * r6, P + g * n * nv,
                                                                        work);
            Py_END_ALLOW_THREADS
            out = PyLong_FromSsize_t(failed);
        }
    }
    free(work);
    PyBuffer_Release(&a);
    PyBuffer_Release(&mb);
    PyBuffer_Release(&pb);
    return out;
}

static PyMethodDef methods[] = {
    {"householder_qr", py_householder_qr, METH_VARARGS,
     "householder_qr(A, G, n, k, qc, Q, R): Q (G, n, qc) and R (G, k, k) of A (G, n, k), n >= k, qc in (n, k)"},
    {"singular_values", py_singular_values, METH_VARARGS,
     "singular_values(A, G, p, q, s) -> frames not converged: s (G, min(p, q)) descending"},
    {"upper_inverse", py_upper_inverse, METH_VARARGS, "upper_inverse(U, G, k, X): X = U^-1, U (G, k, k) upper"},
    {"gram_solve", py_gram_solve, METH_VARARGS,
     "gram_solve(N, G, n, r, X) -> frames not positive definite: X = N (N^T N)^-1, N (G, n, r)"},
    {"contact_qr", py_contact_qr, METH_VARARGS,
     "contact_qr(J, G, n, m, rtol, k, sel, Q, C, e2, smin, Cpinv): the pivoted QR of J_C^T, J_C (G, m, n), see the C"},
    {"group_qr", py_group_qr, METH_VARARGS,
     "group_qr(J, G, n, m, sel, k, Q, C, e2, R_C, R_C_inv, C_pinv): a group's factorization, J_C (G, m, n), see the C"},
    {"projector", py_projector, METH_VARARGS,
     "projector(N, G, nv, r, mu, P) -> frames with NaN: the unweighted projector of a null-space basis N"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernels",
                                    "Batched small dense kernels (see pipeline.dynamics.kernels).", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
