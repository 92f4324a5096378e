import numpy as np
import pytest

from tsaero.timespectral import instance_times, spectral_derivative_matrix, trigonometric_interpolation


@pytest.mark.parametrize("n", [1, 3, 5, 7, 4, 6])
def test_spectral_derivative_is_exact_for_resolved_harmonics(n):
    omega = 0.37
    t = instance_times(n, omega)
    D = np.asarray(spectral_derivative_matrix(n, omega))
    for k in range(0, (n - 1) // 2 + 1):
        u = np.sin(k * omega * t + 0.3) + 2.0
        du = k * omega * np.cos(k * omega * t + 0.3)
        np.testing.assert_allclose(D @ u, du, atol=1e-13)


def test_spectral_derivative_is_antisymmetric_and_kills_constants():
    D = np.asarray(spectral_derivative_matrix(5, 1.3))
    np.testing.assert_allclose(D, -D.T, atol=1e-14)
    np.testing.assert_allclose(D.sum(axis=1), 0.0, atol=1e-14)


def test_bad_instance_count():
    with pytest.raises(ValueError, match="instances"):
        spectral_derivative_matrix(0, 1.0)


def test_trigonometric_interpolation_reproduces_band_limited_signal():
    n, omega = 5, 2.0
    t = instance_times(n, omega)
    f = lambda s: 1.0 + np.cos(omega * s) - 0.5 * np.sin(2 * omega * s)  # noqa: E731
    tt = np.linspace(0, np.pi, 17)
    np.testing.assert_allclose(trigonometric_interpolation(f(t), omega, tt), f(tt), atol=1e-13)
