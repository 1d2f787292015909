"""PCRLB (Tichavský et al. 1998): closed forms, the two recursions, and RMSE ≥ bound."""

from decimal import Decimal, localcontext

import numpy as np
import pytest

from bearingsonly.bounds import pcrlb, position_bound
from bearingsonly.filters import CubatureKalmanFilter
from bearingsonly.models import BearingSensor, ConstantVelocity, StaticTarget, observer_step

SIGMA = np.deg2rad(0.5)


def weaving_observer(K, dt=10.0, speed=0.1):
    """Observer positions ``(K+1, 2)`` on a smoothly weaving course."""
    obs = np.zeros((K + 1, 2))
    for k in range(K):
        obs[k + 1] = observer_step(obs[k], np.deg2rad(45 + 40 * np.sin(k / 10)), speed, dt)
    return obs


def cv_truth(motion, x0, K):
    x = np.empty((K + 1, 4))
    x[0] = x0
    for k in range(K):
        x[k + 1] = motion.propagate(x[k])
    return x


def bearing_row(target_xy, observer_xy):
    """∂/∂(x, y) of atan2(x − x_s, y − y_s), written out here independently."""
    dx, dy = target_xy[0] - observer_xy[0], target_xy[1] - observer_xy[1]
    r2 = dx * dx + dy * dy
    return np.array([dy / r2, -dx / r2])


def decimal_covariance_recursion(F, Q, P0, H, R, digits=50):
    """Reference: the covariance form in 50-digit decimal arithmetic.

    ``P_k = ((F P_{k-1} Fᵀ + Q)⁻¹ + H_kᵀ H_k / R)⁻¹`` with Gauss–Jordan
    inversion; inputs are the float64 matrices converted exactly.
    """

    def dec(A):
        return [[Decimal(float(v)) for v in row] for row in np.atleast_2d(A)]

    def mul(A, B):
        return [
            [sum(A[i][k] * B[k][j] for k in range(len(B))) for j in range(len(B[0]))]
            for i in range(len(A))
        ]

    def add(A, B):
        return [[a + b for a, b in zip(ra, rb, strict=True)] for ra, rb in zip(A, B, strict=True)]

    def transpose(A):
        return [list(col) for col in zip(*A, strict=True)]

    def inv(A):
        n = len(A)
        M = [row[:] + [Decimal(int(i == j)) for j in range(n)] for i, row in enumerate(A)]
        for c in range(n):
            p = max(range(c, n), key=lambda r: abs(M[r][c]))
            M[c], M[p] = M[p], M[c]
            pivot = M[c][c]
            M[c] = [v / pivot for v in M[c]]
            for r in range(n):
                if r != c:
                    f = M[r][c]
                    M[r] = [a - f * b for a, b in zip(M[r], M[c], strict=True)]
        return [row[n:] for row in M]

    out = [np.array(P0, dtype=float)]
    with localcontext() as ctx:
        ctx.prec = digits
        Fd, Qd, P, Rd = dec(F), dec(Q), dec(P0), Decimal(float(R))
        for h in H:
            hd = dec(h)
            info = [[v / Rd for v in row] for row in mul(transpose(hd), hd)]
            P = inv(add(inv(add(mul(mul(Fd, P), transpose(Fd)), Qd)), info))
            out.append(np.array([[float(v) for v in row] for row in P]))
    return np.array(out)


def test_static_target_equals_inverse_summed_fisher_information():
    # Closed form for Q = 0, F = I: J_k = P0⁻¹ + Σ_{j≤k} H_jᵀ H_j / σ², with the
    # bearing rows H_j written out above. rtol 1e-10: a handful of 2x2
    # inversions of matrices with condition number < 1e4.
    K = 40
    target = np.array([20.0, 60.0])
    truth = np.broadcast_to(target, (K + 1, 2))
    obs = weaving_observer(K)
    P0 = np.diag([100.0, 100.0])
    bound = pcrlb(truth, obs, StaticTarget(), BearingSensor(SIGMA), P0)
    J = np.linalg.inv(P0)
    for k in range(1, K + 1):
        h = bearing_row(target, obs[k])
        J = J + np.outer(h, h) / SIGMA**2
        np.testing.assert_allclose(bound[k], np.linalg.inv(J), rtol=1e-10, atol=0)
    # Information only accumulates: every bound is below the previous one
    # (eigenvalues of P_{k-1} − P_k ≥ 0 to round-off).
    steps = np.linalg.eigvalsh(bound[:-1] - bound[1:])
    assert steps.min() > -1e-12 * np.abs(bound).max()


def test_first_bound_is_the_prior_and_forms_are_chosen_by_q():
    K = 5
    obs = weaving_observer(K)
    P0 = np.diag([100.0, 100.0, 1e-4, 1e-4])
    motion = ConstantVelocity(10.0, 1e-9)
    truth = cv_truth(motion, [50.0, 50.0, -0.01, 0.0], K)
    bounds = {}
    for form in ("auto", "information", "covariance"):
        b = pcrlb(truth, obs, motion, BearingSensor(SIGMA), P0, form=form)
        assert b.shape == (K + 1, 4, 4)
        np.testing.assert_array_equal(b[0], P0)
        bounds[form] = b
    # "auto" is the information form when Q is invertible (bit for bit), which differs
    # from the covariance form in the last digits (cancellation against Q⁻¹ ~ 1e9).
    np.testing.assert_array_equal(bounds["auto"], bounds["information"])
    assert not np.array_equal(bounds["auto"], bounds["covariance"])
    # The information form needs Q⁻¹: a static target (Q = 0) must say so, and there
    # "auto" is the covariance form.
    static = np.full((K + 1, 2), 30.0)
    with pytest.raises(ValueError, match="invertible Q"):
        pcrlb(static, obs, StaticTarget(), BearingSensor(SIGMA), np.eye(2), form="information")
    np.testing.assert_array_equal(
        pcrlb(static, obs, StaticTarget(), BearingSensor(SIGMA), np.eye(2), form="auto"),
        pcrlb(static, obs, StaticTarget(), BearingSensor(SIGMA), np.eye(2), form="covariance"))


def test_information_and_covariance_forms_agree_for_well_scaled_q():
    # Both are the same recursion for invertible F (matrix inversion lemma).
    # q = 1e-4 km²/s³ with Δt = 1 s: Q⁻¹ and J are of similar size, so no
    # cancellation; measured 6e-10 relative on the variances, tested at 1e-7.
    K = 120
    motion = ConstantVelocity(1.0, 1e-4)
    truth = cv_truth(motion, [30.0, 40.0, -0.01, 0.0], K)
    obs = weaving_observer(K, dt=1.0, speed=1.0)
    P0 = np.diag([25.0, 25.0, 1e-2, 1e-2])
    a = pcrlb(truth, obs, motion, BearingSensor(SIGMA), P0, form="information")
    b = pcrlb(truth, obs, motion, BearingSensor(SIGMA), P0, form="covariance")
    np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-7 * np.abs(b).max(axis=(-1, -2))[-1])
    np.testing.assert_allclose(position_bound(a), position_bound(b), rtol=1e-7)


def test_both_forms_against_50_digit_reference_at_tiny_q():
    # The documented q = 1e-11 km²/s³ on the paper's geometry (target (100, 100) km,
    # P0 = 10 km / 0.01 km/s std, 30 min at Δt = 10 s). Reference: the
    # covariance recursion in 50-digit decimals (same float64 inputs).
    # * covariance form: measured 1e-12 relative on the variances; test 1e-9.
    # * information form: Q⁻¹ ~ 1e11 against J ~ 1e-2 cancels ~13 digits in
    #   D22 − D21 (J + D11)⁻¹ D12; measured 5e-5 relative (the lead measured
    #   ~7e-5 on another geometry); test 1e-3. Harmless for a bound in plots,
    #   but the covariance form is the accurate one when F is invertible.
    K = 180
    motion = ConstantVelocity(10.0, 1e-11)
    sensor = BearingSensor(SIGMA)
    truth = cv_truth(motion, [100.0, 100.0, -0.01, 0.0], K)
    obs = weaving_observer(K)
    P0 = np.diag([100.0, 100.0, 1e-4, 1e-4])
    H = sensor.jacobian(truth[1:], obs[1:])[:, None, :]
    ref = decimal_covariance_recursion(motion.F, motion.Q, P0, H, sensor.R)
    var_ref = np.diagonal(ref, axis1=-2, axis2=-1)
    for form, rtol in (("covariance", 1e-9), ("information", 1e-3)):
        b = pcrlb(truth, obs, motion, sensor, P0, form=form)
        np.testing.assert_allclose(np.diagonal(b, axis1=-2, axis2=-1), var_ref, rtol=rtol)
    # The information form really is the less accurate one here (so the
    # 1e-3 above is a measured property, not slack).
    info = pcrlb(truth, obs, motion, sensor, P0, form="information")
    err = np.abs(np.diagonal(info, axis1=-2, axis2=-1) / var_ref - 1).max()
    assert err > 1e-7


def test_batched_truths_equal_per_truth():
    # Batched equals per-run for the bound: pcrlb(batch)[b] == pcrlb(batch[b]) (rtol 1e-13).
    rng = np.random.default_rng(41)
    K, B = 20, 3
    motion = ConstantVelocity(10.0, 1e-9)
    starts = np.array([40.0, 60.0, 0.0, 0.0]) + rng.normal(size=(B, 4)) * [5, 5, 0.01, 0.01]
    truth = np.stack([cv_truth(motion, x0, K) for x0 in starts])
    obs = weaving_observer(K)
    P0 = np.diag([25.0, 25.0, 1e-4, 1e-4])
    batched = pcrlb(truth, obs, motion, BearingSensor(SIGMA), P0)
    assert batched.shape == (B, K + 1, 4, 4)
    for b in range(B):
        single = pcrlb(truth[b], obs, motion, BearingSensor(SIGMA), P0)
        np.testing.assert_allclose(batched[b], single, rtol=1e-13, atol=0)


def test_position_bound_hand_value():
    # sqrt(P_xx + P_yy): sqrt(9 + 16) = 5.
    P = np.diag([9.0, 16.0, 1.0, 1.0])
    assert position_bound(P) == pytest.approx(5.0, rel=1e-15)
    assert position_bound(np.stack([P, 4 * P])).tolist() == pytest.approx([5.0, 10.0])


def test_ckf_rmse_is_not_below_the_pcrlb():
    # The PCRLB bounds the MSE of any estimator (a Bayesian bound). Monte Carlo
    # with 1,000 batched CKF runs on a two-leg scene, x̂₀ ~ N(x₀, P₀): at every
    # step RMSE ≥ 0.9 × bound and the time-averaged MSE/bound² ≥ 0.9. Slack for
    # sampling: the MSE over 1,000 runs has a relative std of 3–4.5 %
    # (2 to 1 effective dof per run), so 0.9 on the RMSE (0.81 on the MSE) is
    # > 4σ. Measured with seeds 0–5: min RMSE ratio 0.94–1.00, mean MSE ratio
    # 0.99–1.05.
    runs, K, dt, q = 1000, 60, 10.0, 1e-9
    rng = np.random.default_rng(0)
    motion, sensor = ConstantVelocity(dt, q), BearingSensor(SIGMA)
    x0 = np.array([10.0, 15.0, -0.005, -0.002])
    P0 = np.diag([1.0, 1.0, 0.002**2, 0.002**2])
    truth = np.empty((runs, K + 1, 4))
    truth[:, 0] = x0
    for k in range(K):
        truth[:, k + 1] = motion.propagate(truth[:, k], rng=rng)
    obs = np.zeros((K + 1, 2))
    for k in range(K):
        obs[k + 1] = observer_step(obs[k], 0.0 if k < K // 2 else np.deg2rad(120), 0.1, dt)
    z = sensor.measure(truth, obs, rng=rng)
    mean = x0 + rng.standard_normal((runs, 4)) * np.sqrt(np.diag(P0))
    cov = np.broadcast_to(P0, (runs, 4, 4))
    f = CubatureKalmanFilter(motion, sensor)
    sq_err = [np.sum((mean[:, :2] - truth[:, 0, :2]) ** 2, axis=-1)]
    for k in range(1, K + 1):
        mean, cov = f.predict(mean, cov)
        mean, cov = f.update(mean, cov, z[:, k], obs[k])
        sq_err.append(np.sum((mean[:, :2] - truth[:, k, :2]) ** 2, axis=-1))
    mse = np.mean(sq_err, axis=1)
    bound = pcrlb(truth, np.broadcast_to(obs, (runs, K + 1, 2)), motion, sensor, P0)
    bound2 = position_bound(bound.mean(axis=0)) ** 2  # E over the truths (q > 0)
    ratio = mse / bound2
    assert np.sqrt(ratio).min() >= 0.9, np.sqrt(ratio).min()
    assert ratio.mean() >= 0.9, ratio.mean()


def test_a_bearing_taken_on_the_target_adds_no_information():
    # The observer flies along the x axis through a static target at (5, 0) and is on
    # it at step 5: that bearing is undefined (its Jacobian 0/0), and J became singular,
    # failing the run (found with dopt, 2 actions). It now adds nothing: P_5 = P_4 for a
    # static target (F = I, Q = 0), and every other bound is finite.
    K = 10
    obs = np.column_stack([np.arange(K + 1, dtype=float), np.zeros(K + 1)])
    obs[:, 1] += np.where(np.arange(K + 1) == 5, 0.0, 0.3)  # off the axis but at step 5
    truth = np.tile([5.0, 0.0], (K + 1, 1))
    b = pcrlb(truth, obs, StaticTarget(), BearingSensor(SIGMA), np.eye(2) * 4.0)
    assert np.all(np.isfinite(b))
    np.testing.assert_allclose(b[5], b[4], rtol=1e-12)
    assert np.trace(b[6]) < np.trace(b[5])  # the next bearing informs again
    # On it to round-off, as a flown path lands (7e-15 km in the case found): the same.
    obs[5, 0] += 7e-15
    np.testing.assert_allclose(
        pcrlb(truth, obs, StaticTarget(), BearingSensor(SIGMA), np.eye(2) * 4.0), b,
        rtol=1e-12)
