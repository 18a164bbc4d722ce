"""Plain-numpy reference controllers A1, A2 and H, written from the textbook equations.

These are the slow, readable twins of the compiled controllers (stumpy/filterpy style
cross-implementation oracles).  They use nothing from :mod:`piezoavc.control`: every vector
is an explicit numpy array, every update the equation it implements, and the schedules are
written as plain state machines.  The only package object they may touch is a
:class:`~piezoavc.simulation.plant.Plant` (the harmonic generator of A2 *is* a plant, not
controller code), driven through its public ``step``.

Conventions (the controller protocol of :mod:`piezoavc.control.base`): ``step(x, e_prev)``
first adapts with the error ``e_prev`` (m/s^2) that the previous command produced, then takes
the new reference sample ``x`` (m/s^2) and returns the command ``u`` (V).

FxLMS (docs §10.2-10.4, paper eqs. 35-39)
    reference history ``x_vec(n) = [x(n), x(n-1), ...]``, filtered reference
    ``r(n) = sum_i h_i x(n-i)`` (``h`` the secondary-path FIR, ``n_h`` taps), filtered-reference
    vector ``r_vec(n) = [r(n), ..., r(n-n_w+1)]``, command ``u(n) = w . x_vec(n)[:n_w]`` and
    update ``w <- (1 - mu gamma) w - mu e(n) r_vec(n)`` with the normalised step
    ``mu = mu_bar / (|r_vec|^2 + eps)``.  The update is made only once ``r_vec`` is full of
    samples that were each filtered over a full window, i.e. after ``n_w + n_h - 1``
    reference samples.  A2 is the same filter with the reference replaced by the harmonic
    generator's output and ``h = [0, G]`` (the real gain with one sample of delay, eq. 39).

Command range (docs §10.9; Qiu & Hansen, J. Acoust. Soc. Am. 109, 2815, 2001, and Elliott 2001
on output-constrained FxLMS)
    FxLMS: when ``|u| > u_max`` the command is ``sign(u) u_max`` and, while adapting, ``w`` is
    replaced by its orthogonal projection onto the half-space ``{w : |w . x_vec| <= u_max}``,
    ``w <- w - (u - sign(u) u_max) x_vec / (x_vec . x_vec)``.  H: after each Gauss-Newton
    step, if the peak of ``u(phi) = sum_k a_k cos(k phi) + b_k sin(k phi)`` over ``phi`` (taken
    on 64 K equally spaced phases) exceeds ``u_max - max(rel_step 4/pi u_max, min_step)``,
    ``theta`` is scaled down to it; the command is clipped to ``+-u_max``.

H (docs §10.1, paper eqs. 29-34)
    ``u(n) = sum_k a_k cos(k w0 T t) + b_k sin(k w0 T t)`` with ``t = n mod B`` (block
    oscillator: tables over one block of ``B`` samples holding whole periods) or ``t = n``
    (continuous oscillator).  Blocks alternate settle / measure; a measurement block gives the
    real harmonic error vector ``eps = [mean(e), (2/B) sum e cos(m w0 T t), (2/B) sum e
    sin(m w0 T t), ...]`` (m = 1..N).  Schedule: identify the Jacobian by central differences
    (``theta +- delta_i`` for parameter ``i``, one settle and one measurement block each,
    ``delta = max(rel_step |Gamma_k|, min_step)``), then Gauss-Newton steps
    ``theta <- theta - alpha (J^T W J + reg tr(J^T W J)/n_p I)^-1 J^T W eps``,
    ``W = diag(1, 1/2, ..., 1/2)``, one per settle+measure pair, and after
    ``reidentify_every`` steps identify again around the new ``theta``.
"""

from __future__ import annotations

import math

import numpy as np


class NumpyFxLMS:
    """Textbook normalised FxLMS with leakage (A1; A2 with a ``generator``).

    Parameters
    ----------
    h
        Secondary-path FIR, (m/s^2)/V, shape (n_h,).
    n_taps
        Control filter length ``n_w``.
    mu
        Normalised step ``mu_bar`` (or the raw step with ``normalised=False``).
    leak
        Leakage ``gamma`` (-).
    normalised
        Normalise the step by the filtered-reference energy.
    eps
        Regulariser of the normalisation, (m/s^2)^2.
    generator, generator_gain, generator_scale
        A2's harmonic generator (a plant with ``step(u, xb)``), driven by
        ``generator_gain * x`` (V); its acceleration times ``generator_scale`` is the
        reference entering the filter.
    u_max
        Command range, V (``inf``: unconstrained; see the module doc).
    """

    def __init__(self, h, *, n_taps, mu, leak=0.0, normalised=True, eps=1e-12,
                 generator=None, generator_gain=0.0, generator_scale=1.0, u_max=math.inf):
        self.h = np.asarray(h, dtype=float).copy()
        self.n_w = int(n_taps)
        self.mu_bar = float(mu)
        self.leak = float(leak)
        self.normalised = bool(normalised)
        self.eps = float(eps)
        self.generator = generator
        self.g_gain = float(generator_gain)
        self.g_scale = float(generator_scale)
        self.u_max = float(u_max)
        self.adapting = True
        self.reset()

    def reset(self):
        """Zero weights and histories (the generator is reset by its owner)."""
        self.w = np.zeros(self.n_w)
        self.x_hist = np.zeros(max(self.n_w, self.h.size))  # x(n), x(n-1), ...
        self.r_hist = np.zeros(self.n_w)  # r(n), r(n-1), ...
        self.n_in = 0
        self.n_saturated = 0

    def freeze(self):
        """Stop adapting (weights kept)."""
        self.adapting = False

    def step(self, x, e_prev):
        """Adapt with ``e_prev`` (m/s^2), take ``x`` (m/s^2), return ``u`` (V)."""
        updating = self.adapting and self.n_in >= self.n_w + self.h.size - 1
        if updating:
            r = self.r_hist
            mu = self.mu_bar / (np.dot(r, r) + self.eps) if self.normalised else self.mu_bar
            self.w = (1.0 - mu * self.leak) * self.w - (mu * e_prev) * r
        if self.generator is not None:
            x = self.g_scale * self.generator.step(self.g_gain * x, 0.0)
        self.x_hist = np.concatenate(([x], self.x_hist[:-1]))
        r_new = np.dot(self.h, self.x_hist[: self.h.size])
        self.r_hist = np.concatenate(([r_new], self.r_hist[:-1]))
        self.n_in += 1
        xv = self.x_hist[: self.n_w]
        u = float(np.dot(self.w, xv))
        if abs(u) > self.u_max:
            bound = math.copysign(self.u_max, u)
            if updating:  # project w onto the half-space |w . x_vec| <= u_max
                self.w = self.w - (u - bound) / np.dot(xv, xv) * xv
            u = bound
            self.n_saturated += 1
        return u


class NumpyHarmonic:
    """Textbook block harmonic controller with a Gauss-Newton step (controller H).

    Parameters
    ----------
    f0, fs
        Disturbance frequency and sampling rate, Hz.
    block
        Samples per block ``B``.
    n_harmonics, n_error
        ``K`` controlled and ``N`` demodulated harmonics.
    alpha, rel_step, min_step, reg, reidentify_every
        Step factor (-), perturbation rule (-, V), relative Tikhonov regulariser (-) and the
        number of Gauss-Newton steps between identifications (0: identify once).
    oscillator
        ``"block"`` (phase ``n mod B``) or ``"continuous"`` (phase ``n``).
    u_max
        Command range, V (``inf``: unconstrained; see the module doc).
    track_frequency
        The frequency-error estimator of docs §10.10 (written here from its equations with
        complex numbers; the compiled one works on real and imaginary parts): acquisition
        from the error phasor's lag product during the first identification, a restart at
        the estimate when ``rho`` exceeds ``rho_max``, then ``dw += clip(g arg(Gamma_n
        conj Gamma_{n-1}) / (2 B), rate)``.  Blocks without whole periods of the oscillator
        are fitted by least squares (``numpy.linalg.lstsq`` on the block's basis).
    track_span, track_gain, rate, lam, rho_max, max_restarts
        Span (relative), gain (default ``alpha / 4``), rate (relative per update),
        forgetting factor, rotation ratio and restarts of the estimator.
    n_actuators, n_sensors
        ``N`` commands and ``M`` errors (the multichannel H of docs/platform.md): the
        parameters are every actuator's gains, ``theta = [theta_1, ..., theta_N]``, the
        error vector every sensor's lines, ``eps = [eps_1, ..., eps_M]``, the Jacobian the
        block ``d eps / d theta``; the command range holds each actuator's own command (its
        gains scaled alone); the estimator sums the sensors' lag products (acquisition) and
        the actuators' (tracking), with ``|Z|`` the norm over the sensors, ``|J_1|`` the RMS
        over the actuators of their response norms at f0 and the smallest perturbation.
        ``step`` takes and returns arrays then (scalars at 1 x 1).
    """

    def __init__(self, *, f0, fs, block, n_harmonics, n_error, alpha=1.0, rel_step=0.01,
                 min_step=0.5, reg=1e-9, reidentify_every=10, oscillator="block",
                 track_frequency=True, track_span=0.02, track_gain=None, rate=0.002,
                 lam=0.8, rho_max=0.05, max_restarts=3, u_max=math.inf, n_actuators=1,
                 n_sensors=1):
        self.NA, self.MS = int(n_actuators), int(n_sensors)
        self.w_nom = 2.0 * math.pi * f0 / fs
        self.track = bool(track_frequency)
        self.span = track_span * self.w_nom
        self.gain = alpha / 4 if track_gain is None else track_gain
        self.rate = rate * self.w_nom
        self.lam, self.rho_max, self.max_restarts = lam, rho_max, max_restarts
        self.continuous0 = oscillator == "continuous"
        self.w0T = 2.0 * math.pi * f0 / fs
        self.B = int(block)
        self.K = int(n_harmonics)
        self.N = int(n_error)
        self.alpha = float(alpha)
        self.rel_step = float(rel_step)
        self.min_step = float(min_step)
        self.reg = float(reg)
        self.M = int(reidentify_every)
        self.continuous = oscillator == "continuous"
        self.u_max = float(u_max)
        self.W = np.diag(np.tile(np.concatenate([[1.0], np.full(2 * self.N, 0.5)]), self.MS))
        self.reset()

    # --------------------------------------------------------------- oscillator
    def _phase(self, n):
        """Oscillator phase of sample ``n`` (rad): ``ph0 + w (n - n0)``, or the tables'."""
        if self.continuous:
            return self.ph0 + self.w0T * (n - self.n0)
        return self.w0T * (n % self.B)

    def _set_frequency(self, n, dw):
        ph = self.ph0 + self.w0T * (n - self.n0) if self.continuous else self.w0T * n
        self.ph0 = ph - 2 * math.pi * math.floor(ph / (2 * math.pi))
        self.n0 = n
        self.continuous = True
        self.dw = dw
        self.w0T = self.w_nom + dw

    def _estimate(self, n, eps, theta_meas, njac_before, was_iter):
        """The estimator at the end of the block of samples n-B .. n-1 (docs §10.10)."""
        B = self.B
        cm = (n - 1) - (B - 1) / 2
        x = (self.ph0 + self.w0T * (cm - self.n0) - self.w_nom * cm) if self.continuous else 0.0
        ne, K2 = 2 * self.N + 1, 2 * self.K
        if self.stage == 0:
            z = eps[1::ne] - 1j * eps[2::ne]  # each sensor's phasor at f0
            if self.prev is not None:
                q = np.sum(z * np.conj(self.prev[0]))
                self.Q = self.lam * self.Q + q * np.exp(1j * (x - self.prev[1]))
            self.prev = (z, x)
            if self.n_jac > njac_before:
                est = float(np.clip(np.angle(self.Q) / (2 * B), -self.span, self.span))
                rows = np.concatenate([[r * ne + 1, r * ne + 2] for r in range(self.MS)])
                cols = np.concatenate([[i * K2, i * K2 + 1] for i in range(self.NA)])
                j1 = math.sqrt(0.5 * np.sum(self.J[np.ix_(rows, cols)] ** 2) / self.NA)
                d1 = float(np.min(self.delta[0::K2]))
                rho = (np.linalg.norm(z) * abs(est - self.dw) * 2 * B
                       / (2 * d1 * j1 + 1e-300))
                if rho > self.rho_max and self.restarts < self.max_restarts:
                    self._set_frequency(n, est)
                    self.engaged = True
                    self.restarts += 1
                    self._start_identification()
                else:
                    self.stage = 1
                    self.prev = None
            return
        if was_iter:
            g = theta_meas[0::K2] - 1j * theta_meas[1::K2]  # each actuator's Gamma_1
            if self.prev is not None and self.prev[1] == njac_before and self.engaged:
                q = np.sum(g * np.conj(self.prev[0]))
                if q != 0:
                    d = float(np.clip(self.gain * np.angle(q) / (2 * B), -self.rate, self.rate))
                    self._set_frequency(n, float(np.clip(self.dw + d, -self.span, self.span)))
            self.prev = (g, njac_before)

    # --------------------------------------------------------------- schedule
    def reset(self):
        """Zero gains, identification first, nominal oscillator."""
        self.continuous = self.continuous0
        self.w0T, self.ph0, self.n0, self.dw = self.w_nom, 0.0, 0, 0.0
        self.stage, self.Q, self.prev, self.engaged, self.restarts = 0, 0j, None, False, 0
        self.n_jac = 0
        self.theta = np.zeros(2 * self.K * self.NA)
        self.J = np.zeros(((2 * self.N + 1) * self.MS, 2 * self.K * self.NA))
        self.n = 0
        self.block_e = []
        self.adapting = True
        self.discard = False
        self.limited = np.zeros(self.NA, dtype=bool)
        self.n_saturated = 0
        self.n_saturated_each = np.zeros(self.NA, dtype=int)
        self._start_identification()

    def _start_identification(self):
        mags = np.hypot(self.theta[0::2], self.theta[1::2])  # every actuator's |Gamma_k|
        self.delta = np.repeat(np.maximum(self.rel_step * mags, self.min_step), 2)
        self.phase = "identify"
        self.sub = 0  # perturbation 2 i (+) and 2 i + 1 (-) of parameter i
        self._apply()

    def _apply(self):
        self.theta_app = self.theta.copy()
        if self.adapting and self.phase == "identify":
            i, sign = divmod(self.sub, 2)
            self.theta_app[i] += self.delta[i] if sign == 0 else -self.delta[i]

    def _eps(self, e, ph):
        """Real harmonic vector of the measured block ``e`` (B, M) at phases ``ph`` (rad):
        the sensors' vectors one after the other."""
        return np.concatenate([self._eps1(e[:, j], ph) for j in range(e.shape[1])])

    def _eps1(self, e, ph):
        """Real harmonic vector of one sensor's block ``e`` at oscillator phases ``ph``."""
        m = np.arange(1, self.N + 1)[:, None]
        c = np.cos(m * ph[None, :])
        s = np.sin(m * ph[None, :])
        per = self.w0T * self.B / (2 * math.pi)
        if self.continuous and abs(per - round(per)) > 1e-9:
            basis = np.empty((e.size, 2 * self.N + 1))
            basis[:, 0] = 1.0
            basis[:, 1::2] = c.T
            basis[:, 2::2] = s.T
            return np.linalg.lstsq(basis, e, rcond=None)[0]
        out = np.empty(2 * self.N + 1)
        out[0] = np.mean(e)
        out[1::2] = (2.0 / self.B) * (c @ e)
        out[2::2] = (2.0 / self.B) * (s @ e)
        return out

    def _measured(self, eps):
        if not self.adapting:
            return
        if self.phase == "identify":
            i, sign = divmod(self.sub, 2)
            if sign == 0:
                self.eps_plus = eps
            else:
                self.J[:, i] = (self.eps_plus - eps) / (2.0 * self.delta[i])
            self.sub += 1
            if self.sub == 2 * self.theta.size:
                self.phase = "iterate"
                self.iterations = 0
                self.n_jac += 1
        else:
            A = self.J.T @ self.W @ self.J
            g = self.J.T @ self.W @ eps
            A = A + self.reg * np.trace(A) / A.shape[0] * np.eye(A.shape[0])
            self.theta = self.theta - self.alpha * np.linalg.solve(A, g)
            if math.isfinite(self.u_max):
                lim = self.u_max - max(self.rel_step * 4 / math.pi * self.u_max, self.min_step)
                phi = 2 * math.pi * np.arange(64 * self.K) / (64 * self.K)
                k = np.arange(1, self.K + 1)[:, None]
                th = self.theta.reshape(self.NA, 2 * self.K).copy()  # a row per actuator
                for i in range(self.NA):
                    wave = th[i, 0::2] @ np.cos(k * phi) + th[i, 1::2] @ np.sin(k * phi)
                    peak = np.max(np.abs(wave))
                    self.limited[i] = peak > lim
                    if self.limited[i]:
                        th[i] = th[i] * (lim / peak)
                self.theta = th.ravel()
            self.iterations += 1
            if self.M > 0 and self.iterations >= self.M:
                self._start_identification()
                return
        self._apply()

    # --------------------------------------------------------------- protocol
    def freeze(self):
        """Stop adapting; keep and apply ``theta``."""
        self.adapting = False
        self.theta_app = self.theta.copy()

    def unfreeze(self):
        """Adapt again with a fresh identification around ``theta``.

        The schedule is pairs of a settling and a measurement block from sample 0; the next
        measurement to complete belongs to the pair in progress (at a pair boundary, the one
        that just ended: its last error is consumed by the next step) and is dropped: it holds
        error of the gains before.
        """
        self.adapting = True
        self.discard = self.n != 0
        self._start_identification()

    def step(self, x, e_prev):
        """Take the errors ``e_prev`` (m/s^2) of the previous commands, return ``u`` (V)."""
        scalar = np.ndim(e_prev) == 0
        e_prev = np.atleast_1d(np.asarray(e_prev, dtype=float)).copy()
        if self.n > 0:
            m = self.n - 1  # the sample e_prev belongs to
            blk, j = divmod(m, self.B)
            if blk % 2 == 1:  # a measurement block
                self.block_e.append(e_prev)
                if j == self.B - 1 and self.discard:
                    self.block_e = []
                    self.discard = False
                    self.prev = None  # the estimator's next block has no predecessor
                elif j == self.B - 1:
                    ph = np.array([self._phase(i) for i in range(m - self.B + 1, m + 1)])
                    eps = self._eps(np.array(self.block_e), ph)
                    theta_meas = self.theta_app.copy()
                    njac_before = self.n_jac
                    was_iter = self.phase == "iterate"
                    self._measured(eps)
                    if self.adapting and self.track:
                        self._estimate(self.n, eps, theta_meas, njac_before, was_iter)
                        self._apply()
                    self.block_e = []
        ph = self._phase(self.n)
        k = np.arange(1, self.K + 1)
        th = self.theta_app.reshape(self.NA, 2 * self.K)
        u = th[:, 0::2] @ np.cos(k * ph) + th[:, 1::2] @ np.sin(k * ph)
        held = (np.abs(u) > self.u_max) | self.limited
        self.n_saturated_each += held
        self.n_saturated += bool(np.any(held))
        u = np.clip(u, -self.u_max, self.u_max)
        self.n += 1
        return float(u[0]) if scalar and self.NA == 1 else u


def run_closed_loop(controller, plant, xb, ab, e_prev=0.0):
    """Drive ``controller`` and ``plant`` sample by sample.

    Parameters
    ----------
    controller
        Anything with ``step(x, e_prev) -> u``.
    plant
        A plant with ``step(u, xb) -> e`` (its state and history already set).
    xb, ab
        Base displacement (m) and its acceleration (m/s^2), the reference.
    e_prev
        Error of the sample before the first, m/s^2.

    Returns
    -------
    u, e, e_last
        Commands (V), errors (m/s^2) and the last error (to continue the loop).
    """
    n = len(xb)
    u = np.empty(n)
    e = np.empty(n)
    for k in range(n):
        u[k] = controller.step(ab[k], e_prev)
        e[k] = e_prev = plant.step(u[k], xb[k])
    return u, e, e_prev
