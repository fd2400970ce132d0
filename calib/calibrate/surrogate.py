"""The Gaussian-process surrogate of F_max over coded factors: fit, latent mean/sd, band probability."""
from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from scipy import optimize, stats

NOISE_PRIOR_REL_SD = 0.03   # median of the weak prior on the seed scatter (relative sd of one run)
NOISE_PRIOR_LOG_SD = 1.0    # its spread in natural-log units (95 % between ~0.4 % and ~21 %)


def _kernel(d: int):
    """``C * Matern(nu=2.5, one length scale per factor) + White``: smooth response plus seed noise."""
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    return (ConstantKernel(1.0, (1e-2, 1e2))
            * Matern(length_scale=np.full(d, 0.8), length_scale_bounds=(0.2, 20.0), nu=2.5)
            + WhiteKernel(1e-2, (1e-8, 1.0)))


def _map_optimizer(y_std: float, noise_median: float | None, noise_log_sd: float):
    """An sklearn optimizer maximising the posterior: marginal likelihood times a log-normal prior on the noise sd.

    theta[-1] = log(noise variance / y_std^2); the prior is log(noise sd) ~ N(log noise_median, noise_log_sd^2).
    """
    def optimizer(obj_func, initial_theta, bounds):
        def f(theta):
            val, grad = obj_func(theta, eval_gradient=True)
            if noise_median:
                u = 0.5 * theta[-1] + math.log(y_std) - math.log(noise_median)
                val = val + 0.5 * (u / noise_log_sd) ** 2
                grad = np.array(grad, dtype=float)
                grad[-1] += 0.5 * u / noise_log_sd ** 2
            return val, grad

        r = optimize.minimize(f, initial_theta, jac=True, method="L-BFGS-B", bounds=bounds)
        return r.x, r.fun

    return optimizer


class Surrogate:
    """GP on (coded X, transformed F_max): latent mean/sd, the noise sd and the band probability.

    Kernel ``C * Matern(nu=2.5, one length scale per factor) + White``, ``normalize_y``. The hyperparameters are the
    maximum a posteriori under a weak log-normal prior on the noise sd (median ``noise_median``): with a handful of
    runs the marginal likelihood alone happily interpolates the seed scatter (noise -> 0, an overconfident GP).
    """

    gp: Any  # the fitted sklearn GaussianProcessRegressor

    def __init__(self, X: np.ndarray, y: np.ndarray, log: bool, random_state: int, n_restarts: int = 2,
                 noise_median: float | None = NOISE_PRIOR_REL_SD, noise_log_sd: float = NOISE_PRIOR_LOG_SD,
                 warm: "Surrogate | None" = None):
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessRegressor

        self.log = log
        self.d = X.shape[1]
        t = self.transform(y)
        y_std = float(np.std(t)) or 1.0
        kernel = _kernel(self.d)
        if warm is not None and warm.d == self.d:  # start from the previous fit's hyperparameters
            kernel = warm.gp.kernel_
        self.gp = GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=n_restarts,
                                           random_state=random_state,
                                           optimizer=_map_optimizer(y_std, noise_median, noise_log_sd))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            warnings.simplefilter("ignore", UserWarning)
            self.gp.fit(X, t)
        k = self.gp.kernel_
        scale = float(np.atleast_1d(self.gp._y_train_std)[0])
        self.noise_var = float(k.k2.noise_level) * scale ** 2
        self.length_scales = np.atleast_1d(k.k1.k2.length_scale).astype(float)
        self.kernel_text = str(k)

    def transform(self, f):
        f = np.asarray(f, dtype=float)
        return np.log(f) if self.log else f

    def untransform(self, t):
        t = np.asarray(t, dtype=float)
        return np.exp(t) if self.log else t

    @property
    def noise_sd(self) -> float:
        return math.sqrt(max(self.noise_var, 0.0))

    def predict(self, Xc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latent (seed-averaged) mean and sd, in transformed units (log F for a log response)."""
        Xc = np.atleast_2d(np.asarray(Xc, dtype=float))
        mu, sd = self.gp.predict(Xc, return_std=True)
        var = np.maximum(np.asarray(sd) ** 2 - self.noise_var, 1e-18)
        return np.asarray(mu, dtype=float), np.sqrt(var)

    def band_probability(self, Xc: np.ndarray, lo: float, hi: float) -> np.ndarray:
        mu, sd = self.predict(Xc)
        return stats.norm.cdf((hi - mu) / sd) - stats.norm.cdf((lo - mu) / sd)
