"""Rauch-Tung-Striebel smoother over the forward pass's epochs (the paper's proposed backward filter).

The forward filter is closed-loop: after each epoch's update the error estimate is fed back and reset to
zero, so at every epoch the filtered error is 0 relative to the corrected state and the predicted error
is 0 relative to the state before the correction. The textbook recursion
``x_k|N = x_k + C_k (x_k+1|N - x_k+1|k)``, ``C_k = P_k Phi_k+1^T P_k+1|k^-1`` then reads, with
``e`` the smoothed error relative to the corrected state at each epoch and ``dx`` the correction applied
there: ``e_k = C_k (e_k+1 + dx_k+1)``.

Between epochs (at the IMU rate) the smoothed error and its covariance are interpolated linearly from the
epoch after the last update to the epoch before the next, both relative to the forward states, which
carry the full dynamics.
"""

import os
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from vanpos.containers import Trajectory
from vanpos.filter.forward import ForwardResult, ForwardSource, TrajectorySource, _vertical_sd, epoch_interpolation, \
    estimate_series, time_offset_at, whole_trajectory
from vanpos.filter.kalman import unpack_symmetric
from vanpos.filter.kernel import block_offsets, smoothed_states
from vanpos.filter.layout import FIRST_ESTIMATE, N_PHYSICAL, SENSOR_BLOCKS, SIZES
from vanpos.numba_cache import declare_ahead_of_time, njit


EPOCH_BLOCK = 256
"""Epochs the backward pass takes at a time: each block's gains are one task of the pool
(:data:`GAIN_THREADS`), small enough that the pool keeps ahead of the recursion from the run's last block on,
large enough that a task's overhead (tens of microseconds) is lost in its milliseconds of work."""
GAIN_THREADS = min(2, os.cpu_count() or 1)
"""Threads that compute the gains (:func:`_gains`) beside the recursion (:func:`_recurse`, in the calling
thread): the gains need only the forward pass's records, not the recursion, and take some 70 % of the
backward pass's arithmetic; the compiled loops release the GIL."""
GAINS_AHEAD = 4
"""Blocks whose gains are computed ahead of the recursion at most (their memory: 4 blocks of n^2 doubles per
epoch, 6 MB at n = 28)."""


GAINS_AHEAD_BYTES = 128 * 2**20
"""Most memory the gains made during a forward pass (:class:`GainsAhead`) may take: n^2 doubles per epoch, the
9-minute real drive's 48 MB at n = 28. A run whose gains need more drops them where they outgrow it (the
smoother, going backwards, would use the first ones last): its backward pass makes them all, as without."""


class GainsAhead:
    """The RTS gains (:func:`_gains`) of a forward pass made in a thread while the pass runs, as its epoch records
    come (its ``listener``, :func:`vanpos.filter.forward.run_forward`): the pass holds one core, the gains the
    other, and the backward pass then has mostly the recursion left. The same blocks of :data:`EPOCH_BLOCK` epochs
    as :func:`_smooth` makes, from the same records: the same numbers, bit for bit. Only for a pass whose gains
    fit in :data:`GAINS_AHEAD_BYTES`."""

    def __init__(self, n, budget=GAINS_AHEAD_BYTES):
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="vanpos-gains-ahead")
        self._chunks = []  # (first epoch, P_minus, P_plus, Phi_top, Phi_diag) of the chunks later blocks need
        self._have = 0  # epochs received
        self._next = 0  # the next block's first epoch
        self._room = budget // (8 * n * n)  # epochs whose gains still fit
        self._blocks = {}  # block start -> future of its gains (upper - start, n, n)
        self._args = {}  # block start -> what its gains are made of (for settle)
        self._open = True

    @property
    def active(self):
        """Whether it still takes records (not once the pass's last chunk came, its memory ran out or it was
        cancelled)."""
        return self._open

    def chunk(self, P_minus, P_plus, Phi_top, Phi_diag, last):
        """The pass's next chunk of epoch records (``last``: its final one): every block whose epochs (and the
        next block's first) have come is handed to the thread."""
        if not self._open:
            return
        self._chunks.append((self._have, P_minus, P_plus, Phi_top, Phi_diag))
        self._have += len(P_minus)
        while self._next < self._have and (last or self._next + EPOCH_BLOCK < self._have):
            start, upper = self._next, min(self._have, self._next + EPOCH_BLOCK + 1)
            if upper - start > self._room:  # a long run: the gains kept from its start would be used last, and
                self.cancel()  # would hold their memory all the while; its backward pass makes them all
                return
            self._room -= upper - start
            needed = [c for c in self._chunks if c[0] < upper and c[0] + len(c[1]) > start]
            self._args[start] = (needed, start, upper)
            self._blocks[start] = self._pool.submit(self._made, start)
            self._next += EPOCH_BLOCK
        self._chunks = [c for c in self._chunks if c[0] + len(c[1]) > self._next]
        if last:
            self._close(wait=False)  # the thread finishes its blocks beside what follows the pass

    def _made(self, start):
        return self._block(*self._args.pop(start))

    def _block(self, chunks, start, upper):
        """The gains of epochs ``start:upper`` (all but the last, as :func:`_block_gains`) from the chunks holding
        them: each chunk's rows as they are (views), and for the epoch at a chunk's end, whose gain needs the next
        chunk's first row, those two rows joined (not the whole block copied: ~2 MB, made holding the GIL)."""
        parts = [[c[f][max(start - c[0], 0):upper - c[0]] for f in range(1, 5)] for c in chunks]
        n = parts[0][3].shape[1]
        gains = np.empty((upper - start, n, n))
        at = 0
        for i, part in enumerate(parts):
            rows = len(part[0])
            _gains(*part, gains[at:at + rows - 1])
            if i + 1 < len(parts):  # the chunk's last epoch, with the next chunk's first row
                pair = [np.concatenate([a[-1:], b[:1]]) for a, b in zip(part, parts[i + 1])]
                _gains(*pair, gains[at + rows - 1:at + rows])
            at += rows
        return gains

    def take(self, start, upper):
        """The gains of the block of epochs ``start:upper`` (waiting for the thread), or None where it was not
        made here; each block is taken once."""
        future = self._blocks.pop(start, None)
        if future is None:
            return None
        gains = future.result()
        return gains if len(gains) == upper - start else None

    def cancel(self):
        """Drop what is not made yet (the pass failed, or another replaces it); returns once the thread is done
        (with the block it was making)."""
        for future in self._blocks.values():
            future.cancel()
        self._blocks.clear()
        self._close(wait=True)

    def settle(self):
        """Return once every block handed over is made and the thread is done: before this process forks (a
        writer), which must not inherit a lock a running thread holds (numba's compiler lock, or
        :mod:`vanpos.numba_cache`'s, taken as it loads a compiled loop). The blocks the thread has not begun are
        made here meanwhile, the last first (the calling thread would only wait: two cores on the gains the pass
        left behind, not one)."""
        try:
            for start in sorted(self._blocks, reverse=True):
                future = self._blocks[start]
                if not future.cancel():  # the thread has begun it, so it has every earlier one too
                    break
                made = Future()
                try:
                    made.set_result(self._made(start))
                except Exception as error:  # noqa: BLE001 -- raised where it is taken, as the thread's would be
                    made.set_exception(error)
                self._blocks[start] = made
        finally:
            self._close(wait=True)

    def _close(self, wait):
        self._open = False
        self._chunks = []
        self._pool.shutdown(wait=wait)
        if wait:
            self._args = {}


def smooth_epochs(result: ForwardResult):
    """Smoothed error (E, n) relative to the corrected forward state at each epoch, and covariance (E, n, n)."""
    n = result.layout.n
    Ps = np.empty((len(result.epoch_k), n, n))
    e, _, _ = _smooth(result, np.zeros(3, np.int64), Ps)
    return e, Ps


def smooth_epoch_parts(result: ForwardResult, ahead: GainsAhead | None = None):
    """What the smoothed trajectory needs of :func:`smooth_epochs`, without its (E, n, n) covariances: the
    error (E, n), the covariance's diagonal (E, n), its attitude block (E, 3, 3), and the whole covariance
    (n, n) at the first epoch. ``ahead``: the gains made during the pass, where they were."""
    return _smooth(result, np.asarray(result.layout.block("att"), np.int64), None, first=True, ahead=ahead)


def _smooth(result, att, Ps_out, first=False, ahead=None):
    """The backward pass over the records, last block of :data:`EPOCH_BLOCK` epochs first: each block's
    gains (:func:`_gains`) in a pool of :data:`GAIN_THREADS` threads, the recursion (:func:`_recurse`) here,
    block after block as their gains are ready (the same numbers as one pass in one thread, bit for bit).
    With ``first``, also the smoothed covariance (n, n) at the first epoch (where the recursion ends). The
    blocks whose gains ``ahead`` made (:class:`GainsAhead`) take them from it."""
    if ahead is not None:
        ahead.settle()  # the blocks the pass left behind, the last (the recursion's first) made here first
    dx = np.ascontiguousarray(result.dx[:, list(result.layout.active)])
    count, n = dx.shape
    records = getattr(result, "records", None)
    e = np.zeros((count, n))
    diag = np.empty((count, n))
    att_block = np.empty((count, 3, 3))
    P_next = np.empty((n, n))
    starts = list(range((count - 1) // EPOCH_BLOCK * EPOCH_BLOCK, -1, -EPOCH_BLOCK))

    def rows(name, start, upper):
        if records is not None:
            return records.read(name, start, upper)
        return np.ascontiguousarray(getattr(result, name)[start:upper])

    def block(start):
        """A block's epochs and, unless it is the run's last, the next block's first (whose prediction this
        block's last needs): its records and its gains (in a pool thread)."""
        upper = min(count, start + EPOCH_BLOCK + 1)
        P_minus, P_plus = rows("P_minus", start, upper), rows("P_plus", start, upper)
        gains = ahead.take(start, upper) if ahead is not None else None
        if gains is None:
            gains = _block_gains(P_minus, P_plus, rows("Phi_top", start, upper), rows("Phi_diag", start, upper))
        return P_minus, P_plus, gains

    with ThreadPoolExecutor(GAIN_THREADS, thread_name_prefix="vanpos-gains") as pool:
        pending = [pool.submit(block, start) for start in starts[:GAINS_AHEAD]]
        for i, start in enumerate(starts):
            P_minus, P_plus, gains = pending[i].result()
            pending[i] = None
            if i + GAINS_AHEAD < len(starts):
                pending.append(pool.submit(block, starts[i + GAINS_AHEAD]))
            stop = min(count, start + EPOCH_BLOCK)
            upper = min(count, stop + 1)
            _recurse(P_minus, P_plus, gains, dx[start:upper], att, e[start:upper], diag[start:stop],
                     att_block[start:stop], P_next, stop == count,
                     Ps_out[start:stop] if Ps_out is not None else np.empty((0, n, n)))
    return (e, diag, att_block, P_next) if first else (e, diag, att_block)


def _block_gains(P_minus, P_plus, Phi_top, Phi_diag):
    """(rows, n, n): the gains (:func:`_gains`) of a block's record rows but the last (whose gain needs the next
    row's prediction; left unset)."""
    n = Phi_diag.shape[1]
    gains = np.empty((len(P_minus), n, n))
    _gains(P_minus, P_plus, Phi_top, Phi_diag, gains[:-1])
    return gains


@njit(cache=True, nogil=True, inline="always")
def _predicted(P_minus, k, P_pred):
    """The predicted covariance of record row ``k`` unpacked into ``P_pred``, a 1 on each exactly-zero
    diagonal: a state held exactly (a prior sigma of 0, no process noise) has a zero row and column, and a 1
    there solves for the others and smooths it to 0."""
    unpack_symmetric(P_minus[k], P_pred)
    for i in range(P_pred.shape[0]):
        if P_pred[i, i] == 0.0:
            P_pred[i, i] = 1.0


@njit(cache=True, nogil=True)
def _gains(P_minus, P_plus, Phi_top, Phi_diag, gains):
    """The RTS gains ``C_k = P_k Phi_k+1^T P_k+1|k^-1`` of a block's epochs k = 0 .. len(gains) - 1 into
    ``gains``, from the packed covariances (:func:`vanpos.filter.kalman.pack_symmetric`) and the transitions
    (navigation rows ``Phi_top``, the others' diagonal ``Phi_diag``) of rows k and k + 1."""
    n = Phi_diag.shape[1]
    m = Phi_top.shape[1]
    P_pred = np.empty((n, n))
    P_filt = np.empty((n, n))
    Phi = np.zeros((n, n))
    for k in range(gains.shape[0]):
        Phi[:m] = Phi_top[k + 1]
        for i in range(m, n):
            Phi[i, i] = Phi_diag[k + 1, i]
        _predicted(P_minus, k + 1, P_pred)
        unpack_symmetric(P_plus[k], P_filt)
        gains[k] = np.ascontiguousarray(np.linalg.solve(P_pred, Phi @ P_filt).T)


@njit(cache=True, nogil=True)
def _recurse(P_minus, P_plus, gains, dx, att, e, diag, att_block, P_next, last, Ps_out):
    """The RTS recursion over one block of epochs, with their gains (:func:`_gains`).

    The arrays hold the block's epochs and, unless ``last`` (the run's final block), one epoch more: the
    next block's first, whose error ``e`` and covariance ``P_next`` (its smoothed one, in and out) the
    recursion starts from. Fills the smoothed error ``e``, the diagonal of its covariance ``diag`` and the
    covariance's rows and columns ``att`` (``att_block``); ``Ps_out`` the covariances where it has a row per
    epoch of the block.
    """
    count = diag.shape[0]
    n = dx.shape[1]
    P_pred = np.empty((n, n))
    P_filt = np.empty((n, n))
    D, M, P = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    step = np.empty(n)
    full = Ps_out.shape[0] == count
    for k in range(count - 1, -1, -1):
        if last and k == count - 1:
            unpack_symmetric(P_plus[k], P_next)
            e[k, :] = 0.0
        else:
            _predicted(P_minus, k + 1, P_pred)
            unpack_symmetric(P_plus[k], P_filt)
            C = gains[k]
            # e_k = C (e_k+1 + dx_k+1), P_k = P_filt + C (P_next - P_pred) C^T, symmetrised: the same products
            # as the expressions, into the workspace (no arrays made per epoch)
            for i in range(n):
                step[i] = e[k + 1, i] + dx[k + 1, i]
            np.dot(C, step, e[k])
            for i in range(n):
                for j in range(n):
                    D[i, j] = P_next[i, j] - P_pred[i, j]
            np.dot(C, D, M)
            np.dot(M, C.T, P)
            for i in range(n):
                for j in range(n):
                    P[i, j] += P_filt[i, j]
            for i in range(n):
                for j in range(i, n):
                    value = 0.5 * (P[i, j] + P[j, i])
                    P_next[i, j] = value
                    P_next[j, i] = value
        if full:
            Ps_out[k] = P_next
        for i in range(n):
            diag[k, i] = P_next[i, i]
        if att[0] != att[1]:
            for i in range(3):
                for j in range(3):
                    att_block[k, i, j] = P_next[att[i], att[j]]


def _example(function):
    """Arguments of the types the backward pass gives ``function`` (:func:`_gains` or :func:`_recurse`) where it
    makes the gains itself, from the records' read-only rows: a run longer than :data:`GAINS_AHEAD_BYTES` allows
    takes that way, and would otherwise start numba for it (~1 s) until a build had them (n = 2)."""
    def rows(*shape):
        out = np.zeros(shape)
        out.flags.writeable = False
        return out

    P_minus, P_plus = rows(3, 3), rows(3, 3)
    if function is _gains:
        return P_minus, P_plus, rows(3, 1, 2), rows(3, 2), np.empty((2, 2, 2))
    return (P_minus, P_plus, np.empty((3, 2, 2)), np.zeros((3, 2)), np.zeros(3, np.int64), np.zeros((3, 2)),
            np.empty((2, 2)), np.empty((2, 3, 3)), np.empty((2, 2)), True, np.empty((0, 2, 2)))


declare_ahead_of_time(_gains, lambda: _example(_gains))
declare_ahead_of_time(_recurse, lambda: _example(_recurse))


class SmoothedSource(TrajectorySource):
    """The smoothed trajectory of a :class:`ForwardResult`: between epochs the smoothed error and its
    covariance are interpolated linearly, relative to the forward states (which carry the full dynamics);
    ``extra["sensor"]`` (N, 12) the smoothed bg, ba, sg, sa at every sample; ``P_start`` (n, n) the whole
    smoothed covariance at the first epoch. The smoothed state at stamp
    t_k is that of GPS time t_k - tau(t_k) (smoothed offset and drift, constants). ``ahead``: the gains made
    while the forward pass ran (:class:`GainsAhead`), where they were."""

    def __init__(self, result: ForwardResult, ahead: GainsAhead | None = None):
        super().__init__(result)
        r = result
        e, diag_s, self.att_s, self.P_start = smooth_epoch_parts(r, ahead)
        lay = r.layout
        active = np.asarray(lay.active)
        count = len(r.epoch_k)
        self.n_sensor = sum(SIZES[b] for b in SENSOR_BLOCKS)  # the sensor blocks come first among the estimates
        used = FIRST_ESTIMATE + self.n_sensor  # navigation and sensor errors; the other blocks are kept per epoch
        # the smoothed error in the physical order (zero where not estimated): relative to the state after each
        # epoch's correction, and before it (plus the correction); only the columns the samples need
        inside = active < used
        self.err_after = np.zeros((count, used))
        self.err_after[:, active[inside]] = e[:, inside]
        self.err_before = self.err_after + r.dx[:, :used]
        smoothed = r.estimates.copy()
        beyond = active >= FIRST_ESTIMATE
        smoothed[:, active[beyond] - FIRST_ESTIMATE] += e[:, beyond]
        del e
        var_s = np.full((count, 6), np.nan)
        first = active < 6
        var_s[:, active[first]] = diag_s[:, first]
        self.var_s = var_s
        self.forward_times = ForwardSource(r).times if lay.vertical_reset else None
        if self.shifted:
            t_ref = self.stamps[0]
            tau_epoch = time_offset_at(smoothed, self.stamps[r.epoch_k], t_ref)
            e0, e1, w = epoch_interpolation(r.epoch_k, np.arange(self.n))
            self.held = np.maximum.accumulate(self.stamps - (tau_epoch[e0] * (1 - w) + tau_epoch[e1] * w))
            del e0, e1, w
            self.times = self.stamps - time_offset_at(np.mean(smoothed, axis=0), self.stamps, t_ref)
        self.estimates = estimate_series(r, diag_s, smoothed, self.times)

    def states(self, rows):
        """The forward states at ``rows`` with the smoothed error applied, and the smoothed sensor errors."""
        r = self.result
        states = tuple(r.nav.take(name, rows) for name in ("lla", "v_n", "q_nb"))
        e0, e1, w = epoch_interpolation(r.epoch_k, rows)
        n = len(rows)
        lla, v_n, q_nb = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 4))
        sensor = np.empty((n, self.n_sensor))
        smoothed_states(*states, r.estimates, e0, e1, w, self.err_after, self.err_before, block_offsets(),
                        N_PHYSICAL, lla, v_n, q_nb, sensor)
        return lla, v_n, q_nb, {"sensor": sensor}

    def sigmas(self, index):
        """The smoothed covariance, the same before and after each epoch."""
        return self.var_s, self.var_s, self.att_s, self.att_s

    def vertical_sd(self, index, time):
        """The forward run's vertical sigmas (those of the measurements it was reset from), at its samples."""
        return _vertical_sd(self.result, self.forward_times[index])


def smooth(result: ForwardResult) -> Trajectory:
    """The smoothed trajectory at the IMU rate, with sigmas; ``extra["sensor"]`` (N, 12) the smoothed
    sensor errors bg, ba, sg, sa at the IMU rate; every block's smoothed estimate and sigma per epoch in
    ``estimates`` (whole: a long run takes it block by block from :class:`SmoothedSource`)."""
    return whole_trajectory(SmoothedSource(result))
