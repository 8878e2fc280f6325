"""The smoothing differentiator against analytic references (polynomials, sinusoids, white noise) and
Pinocchio's exponential map (base motion from poses)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from pipeline.state.differentiate import (
    SmoothingDifferentiator,
    base_motion_from_poses,
    cutoff_constant,
    local_polynomial_derivatives,
)

# the fit is a small least-squares solve per sample: exact polynomials come back to rounding of the normal
# equations of a (p+1)-column Vandermonde matrix in u in [-1, 1] (condition ~1e3): 1e-9 relative
POLY_RTOL = 1e-9


def jittered_stamps(rng: np.random.Generator, n: int, dt: float, jitter: float) -> np.ndarray:
    """Stamps at ``dt`` with uniform jitter of +-``jitter * dt``, strictly increasing."""
    return np.arange(n) * dt + rng.uniform(-jitter, jitter, n) * dt


@pytest.mark.parametrize("degree", [2, 3, 4])
def test_polynomials_up_to_the_degree_are_differentiated_exactly_on_uneven_stamps(degree):
    """A polynomial of degree p and its first two derivatives come back exactly at every sample, the
    ends (one-sided windows) included, on stamps with 40% jitter."""
    rng = np.random.default_rng(degree)
    t = jittered_stamps(rng, 400, 0.002, 0.4)
    c = rng.normal(size=(degree + 1, 3))
    x = np.stack([np.polynomial.polynomial.polyval(t, c[:, k]) for k in range(3)], axis=1)
    dx = np.stack([np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyder(c[:, k])) for k in range(3)], 1)
    ddx = np.stack([np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyder(c[:, k], 2))
                    for k in range(3)], 1)
    x0, x1, x2 = local_polynomial_derivatives(t, x, 0.03, degree)
    np.testing.assert_allclose(x0, x, rtol=POLY_RTOL, atol=POLY_RTOL * np.abs(x).max())
    np.testing.assert_allclose(x1, dx, rtol=POLY_RTOL, atol=1e-7 * np.abs(dx).max())
    np.testing.assert_allclose(x2, ddx, rtol=1e-6, atol=1e-6 * np.abs(ddx).max())


@pytest.mark.parametrize("degree", [2, 3])
def test_the_cutoff_is_where_a_sinusoid_keeps_1_over_sqrt2_of_its_amplitude(degree):
    """On uniform stamps, a sinusoid at the configured cutoff is attenuated to 1/sqrt(2) (-3 dB) in the
    interior; one at a fifth of it passes within 2%, its derivatives too; one at 3x the cutoff is
    attenuated below -20 dB (the biweight kernel's sidelobes). The first derivative at a fifth of the cutoff is
    within 2% for degree 3 (degree 2's odd derivatives have degree 1's narrower band: 4% low there)."""
    diff = SmoothingDifferentiator(cutoff_hz=20.0, degree=degree)
    t_ns = np.arange(5000) * 2_000_000  # 500 Hz
    t = t_ns * 1e-9
    inner = slice(200, -200)
    for f, expect, tol in ((20.0, 1 / math.sqrt(2), 0.01), (4.0, 1.0, 0.02)):
        x = np.sin(2 * np.pi * f * t)[:, None]
        x0, x1, _ = diff(t_ns, x)
        amp = np.max(np.abs(x0[inner]))
        assert abs(amp - expect) < tol, (f, amp)
        if f == 4.0 and degree == 3:
            np.testing.assert_allclose(x1[inner, 0], 2 * np.pi * f * np.cos(2 * np.pi * f * t[inner]),
                                       atol=0.02 * 2 * np.pi * f)
    x0, _, _ = diff(t_ns, np.sin(2 * np.pi * 60.0 * t)[:, None])
    assert np.max(np.abs(x0[inner])) < 0.1


def test_second_derivative_of_noisy_velocity_beats_the_forward_difference_by_the_expected_factor():
    """White velocity noise sigma: the forward difference's acceleration noise is sqrt(2) sigma / dt;
    the smoother's first derivative has sigma * sqrt(sum L^2), computed from its own weights; measured
    std agrees with that prediction within 10%, and at 20 Hz it is over 20x below the forward difference."""
    rng = np.random.default_rng(0)
    dt, sigma = 0.002, 5e-3
    t_ns = np.arange(20000) * 2_000_000
    noise = sigma * rng.standard_normal((t_ns.size, 1))
    diff = SmoothingDifferentiator(cutoff_hz=20.0)
    _, a, _ = diff(t_ns, noise)
    inner = a[500:-500, 0]
    fd = np.diff(noise[:, 0]) / dt
    # predicted from the filter itself: its impulse responses at the middle sample, one unit sample at a time
    mid = 100
    eye = np.eye(2 * mid + 1)
    weights = diff(t_ns[: 2 * mid + 1], eye, orders=(1,), at=np.array([mid]))[0][0]
    predicted = sigma * math.sqrt(np.sum(np.square(weights)))
    assert abs(np.std(inner) / predicted - 1.0) < 0.1
    assert np.std(fd) / np.std(inner) > 20.0


def test_a_batch_evaluated_with_its_context_equals_the_whole_signal():
    """Evaluating samples 1000..1999 from a slice holding the window's context on both sides gives the
    same values as evaluating the whole signal (streaming replay batch by batch)."""
    rng = np.random.default_rng(3)
    t = jittered_stamps(rng, 3000, 0.002, 0.3)
    x = np.cumsum(rng.normal(size=(3000, 4)), axis=0)
    h = 0.04
    full = local_polynomial_derivatives(t, x, h, 3, (0, 1, 2), np.arange(1000, 2000))
    a, b = np.searchsorted(t, t[1000] - h), np.searchsorted(t, t[1999] + h, side="right")
    part = local_polynomial_derivatives(t[a:b], x[a:b], h, 3, (0, 1, 2), np.arange(1000, 2000) - a)
    for u, v in zip(full, part, strict=True):
        np.testing.assert_array_equal(u, v)


def test_shared_filters_equal_a_weighted_fit_at_every_sample():
    """Samples of one stamp pattern share one filter (:func:`_filter_rows`'s runs): on integer-ns stamps at a
    constant 500 Hz with jittered stretches and a gap, every sample's derivatives equal an independent weighted
    polynomial fit of its own window (numpy's ``polyfit`` with the biweight weights), at the interior, the ends,
    the jitter and the gap, and in every batching."""
    rng = np.random.default_rng(4)
    dt = 2_000_000
    steps = np.full(1200, dt)
    steps[300:400] += rng.integers(-300_000, 300_000, 100)  # jitter
    steps[700] = 40 * dt  # a gap
    t_ns = 10**12 + np.cumsum(steps).astype(np.int64)
    x = np.cumsum(rng.normal(size=(t_ns.size, 3)), axis=0) * 1e-2
    sd = SmoothingDifferentiator(20.0)
    h = sd.half_width_s
    at = np.concatenate([np.arange(0, 40), np.arange(280, 420), np.arange(680, 730), np.arange(1160, 1200)])
    got = sd(t_ns, x, (0, 1, 2), at)
    t_s = (t_ns - t_ns[0]) / 1e9
    for m, i in enumerate(at):
        near = np.abs(t_s - t_s[i]) <= h
        u = (t_s[near] - t_s[i]) / h
        w = (1 - u * u) ** 2
        c = np.polynomial.polynomial.polyfit(u, x[near], sd.degree, w=np.sqrt(w))  # (p+1, 3)
        for k in range(3):
            ref = math.factorial(k) * c[k] / h**k
            np.testing.assert_allclose(got[k][m], ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    again = sd(t_ns, x, (0, 1, 2), at[::-1])  # another order of the samples: other runs, the same filters
    for g, a in zip(got, again, strict=True):
        np.testing.assert_array_equal(g, a[::-1])


def test_too_few_samples_in_the_window_give_nan_not_a_fit():
    """A window with fewer than 2p + 1 samples (a gap in the stamps) gives NaN for that frame."""
    t = np.concatenate([np.arange(50) * 0.002, 1.0 + np.arange(50) * 0.002])
    x = np.sin(t)[:, None]
    *_, x2 = local_polynomial_derivatives(t, x, 0.005, 3)
    assert np.isnan(x2[:, 0]).all()  # 5 samples per window < 7
    *_, x2 = local_polynomial_derivatives(t, x, 0.03, 3)
    assert np.isfinite(x2).all()


def test_cutoff_constant_matches_the_sampled_filter():
    """K_p from the continuous kernel predicts the -3 dB point of the sampled filter at 1 kHz within 1%."""
    for degree in (2, 3):
        k = cutoff_constant(degree)
        h = 0.05
        n = round(h / 0.001)
        t = np.arange(-n, n + 1) * 0.001
        w = local_polynomial_derivatives(t, np.eye(t.size), h, degree, (0,), np.array([n]))[0][0]
        f = np.linspace(0.1, 3 * k / h, 20000)
        H = np.cos(2 * np.pi * f[:, None] * t[None, :]) @ w
        fc = f[np.argmax(np.abs(H) < 1 / math.sqrt(2))]
        assert abs(fc * h / k - 1) < 0.01


def test_base_motion_from_poses_matches_the_exponential_map():
    """A base moving with a known body angular velocity omega(t) = w0 + w1 t (integrated with Pinocchio's
    exp3 in 0.1 ms steps) and a known world trajectory: the estimated base-frame angular velocity and
    acceleration, linear velocity R^T pdot and its derivative match the analytic values."""
    w0, w1 = np.array([0.3, -0.5, 0.8]), np.array([1.0, 0.4, -0.7])
    fine = 1e-4
    R = np.eye(3)
    t_fine = np.arange(0, 2.0 + fine / 2, fine)
    Rs = []
    for tk in t_fine:
        Rs.append(R)
        # midpoint rule of the body-frame angular velocity: exp3 of the step
        R = R @ pin.exp3((w0 + w1 * (tk + fine / 2)) * fine)
    Rs = np.array(Rs)
    every = 20  # 500 Hz samples
    t = t_fine[::every]
    R_s = Rs[::every]
    quat = np.array([pin.Quaternion(Rk).coeffs() for Rk in R_s])
    pos = np.stack([np.sin(t), 0.5 * t**2, np.cos(2 * t)], 1)
    pdot = np.stack([np.cos(t), t, -2 * np.sin(2 * t)], 1)
    pddot = np.stack([-np.sin(t), np.ones_like(t), -4 * np.cos(2 * t)], 1)
    inner = np.arange(100, len(t) - 100)
    m = base_motion_from_poses(t, pos, quat, 0.04, 3, inner)
    omega = w0 + w1 * t[inner, None]
    np.testing.assert_allclose(m.angular_radps, omega, atol=2e-5)
    np.testing.assert_allclose(m.angular_acc_radps2, np.broadcast_to(w1, omega.shape), atol=2e-3)
    Rt = np.swapaxes(R_s[inner], 1, 2)
    v = (Rt @ pdot[inner, :, None])[:, :, 0]
    np.testing.assert_allclose(m.linear_mps, v, atol=5e-5)
    vdot = (Rt @ pddot[inner, :, None])[:, :, 0] - np.cross(omega, v)
    np.testing.assert_allclose(m.linear_acc_mps2, vdot, atol=5e-3)
