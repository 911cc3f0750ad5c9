"""Kalman-filter algebra, free of navigation: discretisation, prediction, Joseph-form update, gating.

Compiled (numba, ``cache=True``) so the forward loop calls them without leaving machine code; they are
plain functions of arrays, so tests call them from Python too. Shapes: ``n`` states, ``m`` measurement
rows; matrices are C-contiguous float64.
"""

import math

import numpy as np

from vanpos.numba_cache import njit


@njit(cache=True)
def transition_from_rate(A, out):
    """``Phi = expm(A)`` to third order, ``I + A + A^2/2 + A^3/6``, for ``A = F dt`` (n, n)."""
    transition_from_rate_structured(A, A.shape[0], out)


@njit(cache=True)
def predict(P, Phi, Qd):
    """``P <- Phi P Phi^T + Qd`` in place, symmetrised."""
    n = P.shape[0]
    T = Phi @ P @ Phi.T
    for i in range(n):
        for j in range(i, n):
            value = 0.5 * (T[i, j] + T[j, i]) + 0.5 * (Qd[i, j] + Qd[j, i])
            P[i, j] = value
            P[j, i] = value


@njit(cache=True)
def times_transpose_into(A, B, out):
    """``out = A B^T`` for ``A`` (n, k), ``B`` (m, k) into ``out`` (n, m)."""
    for i in range(A.shape[0]):
        for a in range(B.shape[0]):
            total = 0.0
            for k in range(A.shape[1]):
                total += A[i, k] * B[a, k]
            out[i, a] = total


@njit(cache=True)
def sparse_transpose_into(A, H, out):
    """``out = A H^T`` as :func:`times_transpose_into` for a mostly zero ``H`` (m, k) (a measurement's rows):
    the products of its non-zero entries only, summed in the same order. A zero's product adds nothing to a
    sum that starts at 0 (whose sign it may not flip), so the numbers are the same, for a finite ``A``."""
    n = A.shape[0]
    for a in range(H.shape[0]):
        for i in range(n):
            out[i, a] = 0.0
        for k in range(H.shape[1]):
            h = H[a, k]
            if h != 0.0:
                for i in range(n):
                    out[i, a] += A[i, k] * h


@njit(cache=True)
def _structured_product(A, B, m, out):
    """``out = A B`` for ``A`` and ``B`` whose rows from ``m`` on hold only their diagonal."""
    n = A.shape[0]
    out[:, :] = 0.0
    for i in range(m):
        for k in range(n):
            a = A[i, k]
            if a == 0.0:
                continue
            if k < m:
                for j in range(n):
                    out[i, j] += a * B[k, j]
            else:
                out[i, k] += a * B[k, k]
    for i in range(m, n):
        out[i, i] = A[i, i] * B[i, i]


@njit(cache=True)
def transition_from_rate_structured(A, m, out):
    """:func:`transition_from_rate` for ``A`` whose rows from ``m`` on hold only their diagonal.

    The error model has that shape (navigation rows first, sensor and measurement-error states after
    with at most a Gauss-Markov decay); the powers then cost O(m^2 n) instead of O(n^3).
    """
    n = A.shape[0]
    transition_into(A, m, out, np.empty((n, n)), np.empty((n, n)))


@njit(cache=True)
def transition_into(A, m, out, A2, A3):
    """:func:`transition_from_rate_structured` with the workspace ``A2``, ``A3`` (n, n) given. A row from ``m``
    on is zero but its diagonal, as the sum of its zeros is."""
    n = A.shape[0]
    _structured_product(A, A, m, A2)
    _structured_product(A, A2, m, A3)
    for i in range(m):
        for j in range(n):
            out[i, j] = A[i, j] + 0.5 * A2[i, j] + A3[i, j] / 6.0
        out[i, i] += 1.0
    for i in range(m, n):
        for j in range(n):
            out[i, j] = 0.0
        out[i, i] = A[i, i] + 0.5 * A2[i, i] + A3[i, i] / 6.0
        out[i, i] += 1.0


@njit(cache=True)
def _top_product(A, X, m, out):
    """``out[:m] = A[:m] X`` (X (k, j)), each element the sum of its products in the order of the inner
    index from 0 (the dot product's order), the innermost loop along ``X``'s rows (vector instructions). A
    zero of ``A`` is skipped: its products are zeros, which change no sum (of a finite ``X``; a sum that
    starts at +0 is never -0, and -0 added to +0 is +0), so the numbers are those of every product."""
    for i in range(m):
        for j in range(X.shape[1]):
            out[i, j] = 0.0
        for k in range(X.shape[0]):
            a = A[i, k]
            if a == 0.0:
                continue
            for j in range(X.shape[1]):
                out[i, j] += a * X[k, j]


@njit(cache=True)
def congruence_into(Phi, P, m, T, TT, outT, out):
    """``out = Phi P Phi^T`` for ``Phi`` whose rows from ``m`` on hold only their diagonal, in O(m n^2), with
    the workspace ``T``, ``TT`` (n, n) and ``outT`` (m, n): ``T = Phi P``, then ``(Phi T^T)^T``, both by
    :func:`_top_product` (the same numbers as the dot products, faster)."""
    n = P.shape[0]
    _top_product(Phi, P, m, T)
    for i in range(m, n):
        d = Phi[i, i]
        for j in range(n):
            T[i, j] = d * P[i, j]
    for i in range(n):
        for k in range(n):
            TT[k, i] = T[i, k]
    _top_product(Phi, TT, m, outT)
    for i in range(n):
        for a in range(m):
            out[i, a] = outT[a, i]
        for j in range(m, n):
            out[i, j] = T[i, j] * Phi[j, j]


@njit(cache=True)
def noise_congruence_into(Phi, Q, m, TT, outT, out):
    """:func:`congruence_into`'s ``out = Phi Q Phi^T`` for a ``Q`` shaped like the process noise, bit for bit
    (finite numbers), in O(m^2 n) instead of O(m n^2): ``Q``'s rows from ``m`` on hold only their diagonal
    (each sensor state's own noise) and its top right block ``Q[:m, m:]`` is zero. Workspace ``TT`` (n, m),
    ``outT`` (m, n).

    ``T = Phi Q`` is ``congruence_into``'s with its sums over the rows of ``Q`` from ``m`` on left out in
    the left columns, whose entries there are zeros (a zero changes no sum that starts at +0), and a right
    column's sum its one product; then ``Phi T^T`` by :func:`_top_product` as there. The rows of ``out`` from
    ``m`` on: each entry a sum of zeros and one product, the same way.
    """
    n = Q.shape[0]
    _top_product(Phi, Q[:m, :m], m, outT)  # T's top left block, into outT[:, :m]
    for i in range(m):  # TT = T[:m]^T
        for j in range(m):
            TT[j, i] = outT[i, j]
        for j in range(m, n):
            TT[j, i] = 0.0 + Phi[i, j] * Q[j, j]
    _top_product(Phi, TT, m, outT)  # outT[a, i] = sum_k Phi[a, k] T[i, k], the top rows i < m
    for i in range(m):
        for a in range(m):
            out[i, a] = outT[a, i]
        for j in range(m, n):
            out[i, j] = TT[j, i] * Phi[j, j]
    for i in range(m, n):
        d = Phi[i, i]
        t = d * Q[i, i]
        for a in range(m):
            out[i, a] = 0.0 + Phi[a, i] * t
        for j in range(m, n):
            out[i, j] = d * Q[i, j] * Phi[j, j]


@njit(cache=True)
def predict_structured(P, Phi, Qc_dt, m):
    """``P <- Phi P Phi^T + Qd`` with the trapezoidal ``Qd`` of :func:`discrete_noise`, for the
    structured ``Phi`` of :func:`transition_from_rate_structured` and a ``Qc_dt`` shaped as the process
    noise is (:func:`noise_congruence_into`: the rows from ``m`` on only their diagonal); in place,
    symmetrised."""
    n = P.shape[0]
    predict_into(P, Phi, Qc_dt, m, np.empty((4, n, n)), np.empty((m, n)))


@njit(cache=True)
def predict_into(P, Phi, Qc_dt, m, work, workT):
    """:func:`predict_structured` with the workspace ``work`` (4, n, n) and ``workT`` (m, n) given."""
    n = P.shape[0]
    T, Q = work[2], work[3]
    congruence_into(Phi, P, m, work[0], work[1], workT, T)
    noise_congruence_into(Phi, Qc_dt, m, work[0].ravel()[:n * m].reshape((n, m)), workT, Q)
    for i in range(n):
        for j in range(i, n):
            value = 0.5 * (T[i, j] + T[j, i]) + 0.25 * (Q[i, j] + Q[j, i] + Qc_dt[i, j] + Qc_dt[j, i])
            P[i, j] = value
            P[j, i] = value


@njit(cache=True)
def discrete_noise(Phi, Qc_dt):
    """Trapezoidal discrete process noise ``(Phi Q Phi^T + Q) / 2`` for ``Q = Qc dt`` (n, n)."""
    return 0.5 * (Phi @ Qc_dt @ Phi.T + Qc_dt)


@njit(cache=True)
def innovation_statistics(P, H, R, innovation):
    """Innovation covariance ``S = H P H^T + R`` and the normalised innovation squared (NIS; NaN where
    ``S`` is not positive definite). Allocating face of :func:`innovation_into`."""
    n, m = P.shape[0], H.shape[0]
    S = np.empty((m, m))
    nis = innovation_into(P, H, R, innovation, np.empty((n, m)), S, np.empty((m, m)), np.empty(m))
    return S, nis


@njit(cache=True)
def joseph_update(P, H, R, S, innovation):
    """Update ``P`` in place in Joseph form; returns the state correction ``dx = K innovation``.

    The filter's innovation is predicted minus measured (:mod:`vanpos.filter.kernel`), and the
    correction is the estimated error, taken off the state by the closed-loop feedback. Allocating
    face of :func:`joseph_update_into` (``R`` is already in ``S``).
    """
    n, m = P.shape[0], H.shape[0]
    PHt = np.empty((n, m))
    times_transpose_into(P, H, PHt)
    L = np.empty((m, m))
    dx = np.empty(n)
    if not cholesky_into(S, L):
        dx[:] = np.nan
        return dx
    joseph_update_into(P, PHt, S, L, innovation, np.empty((m, n)), np.empty((m, n)), np.empty((m, n)), dx)
    return dx


@njit(cache=True)
def cholesky_into(S, L):
    """Lower Cholesky factor ``L`` of the symmetric ``S`` (m, m); False when ``S`` is not positive definite."""
    m = S.shape[0]
    for j in range(m):
        total = S[j, j]
        for k in range(j):
            total -= L[j, k] * L[j, k]
        if not total > 0.0:
            return False
        d = math.sqrt(total)
        L[j, j] = d
        for i in range(j + 1, m):
            total = S[i, j]
            for k in range(j):
                total -= L[i, k] * L[j, k]
            L[i, j] = total / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True)
def innovation_into(P, H, R, innovation, PHt, S, L, y):
    """:func:`innovation_statistics` without allocating: fills ``PHt = P H^T`` (n, m), ``S = H P H^T + R``
    and its Cholesky factor ``L`` (m, m); returns the NIS (NaN where ``S`` is not positive definite).
    ``y`` (m,) is workspace."""
    n = P.shape[0]
    m = H.shape[0]
    sparse_transpose_into(P, H, PHt)
    for a in range(m):
        for b in range(m):
            total = R[a, b]
            for k in range(n):
                total += H[a, k] * PHt[k, b]
            S[a, b] = total
    for a in range(m):  # symmetric to rounding
        for b in range(a + 1, m):
            value = 0.5 * (S[a, b] + S[b, a])
            S[a, b] = value
            S[b, a] = value
    if not cholesky_into(S, L):
        return np.nan
    nis = 0.0
    for i in range(m):
        total = innovation[i]
        for k in range(i):
            total -= L[i, k] * y[k]
        y[i] = total / L[i, i]
        nis += y[i] * y[i]
    return nis


@njit(cache=True)
def _substitute(L, X, lower):
    """``X <- L^-1 X`` (``lower``) or ``L^-T X``, in place, for the lower triangular ``L`` (m, m) and ``X``
    (m, n) whose columns are right-hand sides: row by row (forward, or backward for ``L^T``), each element
    its right-hand side minus the products in the order of the rows, then divided by the diagonal, the
    columns innermost."""
    m, n = X.shape
    for step in range(m):
        r = step if lower else m - 1 - step
        lo, hi = (0, r) if lower else (r + 1, m)
        for k in range(lo, hi):
            c = L[r, k] if lower else L[k, r]
            for i in range(n):
                X[r, i] -= c * X[k, i]
        d = L[r, r]
        for i in range(n):
            X[r, i] /= d


@njit(cache=True)
def joseph_update_into(P, PHt, S, L, innovation, KT, KST, PHtT, dx):
    """:func:`joseph_update` without allocating, from the products :func:`innovation_into` left: the
    correction ``K innovation`` into ``dx`` (n,); ``KT``, ``KST``, ``PHtT`` (m, n) workspace (the gain
    ``K = P H^T S^-1``, ``K S`` and ``P H^T``, transposed).

    The gain solves ``L L^T k_i = (P H^T)_i`` for every state's row i, ``P <- P - K H P - P H^T K^T + K S K^T``
    element by element; every number is summed in the order of the measurement's rows, as one row's
    substitution at a time would, with the state index innermost (vector instructions); the upper triangle
    of ``P`` row by row, mirrored into the lower."""
    n = P.shape[0]
    m = S.shape[0]
    for a in range(m):
        for i in range(n):
            PHtT[a, i] = PHt[i, a]
    KT[:, :] = PHtT
    _substitute(L, KT, True)  # L y = b, every state's row at once
    _substitute(L, KT, False)  # L^T x = y
    _top_product(S.T, KT, m, KST)  # (K S)^T = S^T K^T
    for i in range(n):
        for a in range(m):
            k, h, s = -KT[a, i], PHt[i, a], KST[a, i]
            for j in range(i, n):  # reads only the upper triangle, which no earlier row has written
                P[i, j] += k * PHtT[a, j] - h * KT[a, j] + s * KT[a, j]
        for j in range(i + 1, n):
            P[j, i] = P[i, j]
    for i in range(n):
        total = 0.0
        for a in range(m):
            total += KT[a, i] * innovation[a]
        dx[i] = total


@njit(cache=True)
def chi2_gate(nis, threshold):
    """True when the measurement passes: NIS finite and within ``threshold`` (inf disables gating)."""
    return math.isfinite(nis) and nis <= threshold


def rts_step(P_filtered, P_predicted_next, Phi_next, x_filtered, x_smoothed_next, x_predicted_next,
             P_smoothed_next):
    """One Rauch-Tung-Striebel backward step (textbook form, numpy).

    ``C = P_k Phi^T P_{k+1|k}^-1``; ``x_k|N = x_k + C (x_{k+1|N} - x_{k+1|k})``;
    ``P_k|N = P_k + C (P_{k+1|N} - P_{k+1|k}) C^T``. Returns (x_k|N, P_k|N).
    """
    C = np.linalg.solve(P_predicted_next, Phi_next @ P_filtered).T
    x = x_filtered + C @ (x_smoothed_next - x_predicted_next)
    P = P_filtered + C @ (P_smoothed_next - P_predicted_next) @ C.T
    return x, 0.5 * (P + P.T)


@njit(cache=True)
def packed_index(i, j, n):
    """Index of element (i, j) of a symmetric (n, n) matrix in its packed upper triangle (row by row)."""
    if i > j:
        i, j = j, i
    return i * n - i * (i - 1) // 2 + (j - i)


@njit(cache=True)
def pack_symmetric(P, out):
    """The upper triangle of the symmetric ``P`` (n, n), row by row, into ``out`` (n (n + 1) / 2,): a
    covariance stored in half the memory, exactly (the filter keeps its covariances exactly symmetric)."""
    n = P.shape[0]
    k = 0
    for i in range(n):
        for j in range(i, n):
            out[k] = P[i, j]
            k += 1


@njit(cache=True)
def unpack_symmetric(packed, out):
    """The symmetric (n, n) ``out`` from its packed upper triangle (:func:`pack_symmetric`)."""
    n = out.shape[0]
    k = 0
    for i in range(n):
        for j in range(i, n):
            out[i, j] = packed[k]
            out[j, i] = packed[k]
            k += 1


def pack_stack(P):
    """(E, n, n) symmetric matrices -> (E, n (n + 1) / 2) packed upper triangles (numpy)."""
    P = np.asarray(P)
    iu = np.triu_indices(P.shape[-1])
    return np.ascontiguousarray(P[..., iu[0], iu[1]])


def unpack_stack(packed, n):
    """(E, n (n + 1) / 2) packed upper triangles -> (E, n, n) symmetric matrices (numpy)."""
    packed = np.asarray(packed)
    out = np.empty(packed.shape[:-1] + (n, n))
    iu = np.triu_indices(n)
    out[..., iu[0], iu[1]] = packed
    out[..., iu[1], iu[0]] = packed
    return out
