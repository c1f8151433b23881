"""The numerical tools of the servo identification's fits: the log on a uniform grid,
Savitzky-Golay smoothing and a zero-phase low-pass, a linear least-squares fit with standard
deviations from the Jacobian inflated by the residuals' correlation time, the dead zone."""
from __future__ import annotations

import numpy as np

from .bench import TIME


def uniform_grid(log: dict[str, np.ndarray]) -> tuple[float, dict[str, np.ndarray]]:
    """The log on a uniform grid at its median interval (linear interpolation where the
    logger jittered by more than 1 %)."""
    t = log[TIME]
    dt = np.diff(t)
    h = float(np.median(dt))
    if np.max(np.abs(dt - h)) <= 0.01 * h:
        return h, {k: v.copy() for k, v in log.items()}
    grid = t[0] + h * np.arange(int((t[-1] - t[0]) / h) + 1)
    return h, {k: (grid if k == TIME else np.interp(grid, t, v)) for k, v in log.items()}


def smoothed(x: np.ndarray, h: float, deriv: int = 0, width: float = 0.025) -> np.ndarray:
    """Savitzky-Golay (cubic) estimate of x or its derivatives over `width` seconds."""
    from scipy.signal import savgol_filter
    n = max(7, int(round(width / h)) | 1)
    return savgol_filter(x, n, 3, deriv=deriv, delta=h, mode="interp")


def lowpass_filter(h: float, cutoff: float = 10.0):
    """A zero-phase 4th-order Butterworth low-pass at `cutoff` Hz (a few times the loop's
    bandwidth, far below the sampling rate)."""
    from scipy.signal import butter, sosfiltfilt
    sos = butter(4, min(cutoff, 0.2 / h), fs=1.0 / h, output="sos")
    return lambda x: sosfiltfilt(sos, x)


def _correlation_time(r: np.ndarray) -> float:
    """Integrated autocorrelation time of the residuals (samples), >= 1: the factor by
    which their correlation inflates the variance of a least-squares estimate."""
    r = r - r.mean()
    n = len(r)
    spectrum = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[:n]
    if acf[0] <= 0.0:
        return 1.0
    rho = acf[1:n // 4] / acf[0]
    first_negative = np.flatnonzero(rho <= 0.0)
    rho = rho[:first_negative[0]] if first_negative.size else rho
    return 1.0 + 2.0 * float(rho.sum())


def linear_fit(A: np.ndarray, y: np.ndarray, x0: np.ndarray, bounds=(-np.inf, np.inf)):
    """least_squares on A x = y: (x, sigma, rms residual)."""
    from scipy.optimize import least_squares
    sol = least_squares(lambda x: A @ x - y, x0, jac=lambda x: A, bounds=bounds, method="trf")
    return sol.x, sigma_of(sol), float(np.sqrt(np.mean(sol.fun ** 2)))


def sigma_of(sol) -> np.ndarray:
    """Standard deviations of least_squares' solution from its Jacobian, inflated by the
    residuals' correlation time."""
    J, r = sol.jac, sol.fun
    dof = max(1, len(r) - len(sol.x))
    s2 = float(r @ r) / dof * _correlation_time(r)
    try:
        cov = np.linalg.inv(J.T @ J) * s2
    except np.linalg.LinAlgError:
        return np.full(len(sol.x), np.inf)
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def deadzone(e: np.ndarray, half: float) -> np.ndarray:
    return np.sign(e) * np.maximum(np.abs(e) - half, 0.0)
