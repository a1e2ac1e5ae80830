"""Unlabeled in-domain image retrieval, IIR (§3.3): a multivariate normal over gold image features
scores unlabeled images by log density, and the top M are kept.

The paper fits X ~ N_D(μ, Σ) to the CLIP image features of the gold images (N x D) and regards the
density of an unlabeled image's feature as how in-domain it is. Here μ is the sample mean and Σ the
maximum-likelihood covariance (divided by N). When that Σ is singular (N <= D, or features that
span fewer than D dimensions) it is replaced by the Ledoit-Wolf shrinkage estimate
(1 - s) Σ + s (tr Σ / D) I with the analytic s of Ledoit & Wolf (2004), the estimator of
``sklearn.covariance.ledoit_wolf``; ``shrinkage`` in :class:`IIRConfig` picks another rule.

The model keeps the Cholesky factor L of the covariance (Σ = L Lᵀ) and log det Σ, so scoring is
one triangular solve per chunk. Everything runs in float64 torch on the CPU by default; numpy
inputs give numpy outputs, tensor inputs give tensors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ela.platform.checks import above, at_least

SHRINKAGE_RULES = ("auto", "ledoit_wolf", "none")


@dataclass
class IIRConfig:
    """How IIR fits the gold distribution and how many unlabeled images it keeps."""

    # images retrieved from the unlabeled pool (the paper keeps M ≈ 3.6M of 12M)
    top_m: int = at_least(1, default=1000)
    # "auto": Ledoit-Wolf only when Σ is singular; "ledoit_wolf": always; "none"; or a fixed s in 0..1
    shrinkage: str | float = "auto"
    condition_limit: float = above(0, default=1e12)  # "auto" calls Σ singular above this condition number
    # rows scored per triangular solve, bounds memory for large pools
    chunk_size: int = at_least(1, default=65536)


@dataclass
class GaussianModel:
    """A fitted N_D(μ, Σ): ``mean`` [D], ``cholesky`` [D, D] lower-triangular with Σ = L Lᵀ, and
    ``log_det`` = log det Σ. ``shrinkage`` is the s used (0 = the sample covariance)."""

    mean: torch.Tensor
    cholesky: torch.Tensor
    log_det: float
    shrinkage: float

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])

    @property
    def covariance(self) -> torch.Tensor:
        """Σ = L Lᵀ, ``[D, D]``."""
        return self.cholesky @ self.cholesky.T

    @property
    def precision(self) -> torch.Tensor:
        """Σ⁻¹, ``[D, D]`` (computed from the Cholesky factor)."""
        return torch.cholesky_inverse(self.cholesky)

    def state_dict(self) -> dict[str, Any]:
        """Plain tensors and floats, for ``torch.save`` and ``torch.load(weights_only=True)``."""
        return {
            "mean": self.mean,
            "cholesky": self.cholesky,
            "log_det": self.log_det,
            "shrinkage": self.shrinkage,
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> GaussianModel:
        return cls(state["mean"], state["cholesky"], float(state["log_det"]), float(state["shrinkage"]))


def _as_tensor(features: Any, name: str) -> torch.Tensor:
    """A float64 CPU ``[N, D]`` tensor from a tensor or an array-like."""
    x = (
        features.detach().to("cpu", torch.float64)
        if torch.is_tensor(features)
        else torch.as_tensor(np.asarray(features, dtype=np.float64))
    )
    if x.ndim != 2 or x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(
            f"{name}: expected a [N, D] feature matrix with N, D >= 1, got shape {list(x.shape)}"
        )
    if not torch.isfinite(x).all():
        row = int(torch.nonzero(~torch.isfinite(x).all(dim=1))[0])
        raise ValueError(f"{name}: row {row} has NaN or inf features")
    return x


def ledoit_wolf_shrinkage(centered: torch.Tensor) -> float:
    """The Ledoit-Wolf shrinkage s in 0..1 for centered features ``[N, D]`` (as sklearn computes it)."""
    n, d = centered.shape
    x2 = centered**2
    emp_cov_trace = x2.sum(dim=0) / n
    mu = float(emp_cov_trace.sum()) / d
    delta_ = float(((centered.T @ centered) ** 2).sum()) / n**2
    beta_ = float((x2.T @ x2).sum())
    beta = (beta_ / n - delta_) / (d * n)
    delta = (delta_ - 2.0 * mu * float(emp_cov_trace.sum()) + d * mu**2) / d
    beta = min(beta, delta)
    return 0.0 if beta == 0 else beta / delta


def _is_singular(cov: torch.Tensor, n: int, condition_limit: float) -> bool:
    if n <= cov.shape[0]:
        return True  # N <= D samples span at most N - 1 dimensions
    eig = torch.linalg.eigvalsh(cov)
    return bool(eig[0] <= 0 or eig[-1] / eig[0] > condition_limit)


def fit_gaussian(features: Any, config: IIRConfig | None = None) -> GaussianModel:
    """Fit N_D(μ, Σ) to gold image features.

    Args:
        features: ``[N, D]`` features of the gold images (e.g. CLIP image embeddings), N >= 2.
        config: the shrinkage rule (:class:`IIRConfig`); defaults apply when None.

    Returns:
        A :class:`GaussianModel` with float64 CPU tensors.
    """
    config = config or IIRConfig()
    x = _as_tensor(features, "features")
    n, d = x.shape
    if n < 2:
        raise ValueError(f"features: expected at least 2 rows to estimate a covariance, got {n}")
    mean = x.mean(dim=0)
    centered = x - mean
    cov = centered.T @ centered / n
    trace_mean = float(torch.trace(cov)) / d
    if trace_mean <= 0:
        raise ValueError(f"features: all {n} rows are identical; a covariance cannot be estimated")
    rule = config.shrinkage
    if isinstance(rule, str) and rule not in SHRINKAGE_RULES:
        raise ValueError(
            f"IIRConfig.shrinkage: expected one of {SHRINKAGE_RULES} or a number in 0..1, got {rule!r}"
        )
    if rule == "auto":
        s = ledoit_wolf_shrinkage(centered) if _is_singular(cov, n, config.condition_limit) else 0.0
    elif rule == "ledoit_wolf":
        s = ledoit_wolf_shrinkage(centered)
    elif rule == "none":
        s = 0.0
    else:
        s = float(rule)
        if not 0.0 <= s <= 1.0:
            raise ValueError(f"IIRConfig.shrinkage: expected a number in 0..1, got {rule!r}")
    shrunk = (1.0 - s) * cov + s * trace_mean * torch.eye(d, dtype=torch.float64)
    chol, info = torch.linalg.cholesky_ex(shrunk)
    if int(info) != 0 and rule == "auto":
        # Ledoit-Wolf can return s = 0 on a singular Σ (e.g. N = 2); load the diagonal just enough.
        s = max(s, 1e-6)
        shrunk = (1.0 - s) * cov + s * trace_mean * torch.eye(d, dtype=torch.float64)
        chol, info = torch.linalg.cholesky_ex(shrunk)
    if int(info) != 0:
        raise ValueError(
            f"features: the covariance of {n} x {d} features with shrinkage {s:g} is not positive definite; "
            "use IIRConfig.shrinkage='auto' or 'ledoit_wolf' (or more gold images than feature dimensions)"
        )
    log_det = 2.0 * float(torch.log(torch.diagonal(chol)).sum())
    return GaussianModel(mean=mean, cholesky=chol, log_det=log_det, shrinkage=float(s))


def _log_density_tensor(model: GaussianModel, x: torch.Tensor, chunk_size: int) -> torch.Tensor:
    out = torch.empty(x.shape[0], dtype=torch.float64)
    const = model.dim * math.log(2.0 * math.pi) + model.log_det
    for start in range(0, x.shape[0], chunk_size):
        diff = (x[start : start + chunk_size] - model.mean).T  # [D, chunk]
        z = torch.linalg.solve_triangular(model.cholesky, diff, upper=False)  # L z = x - μ
        out[start : start + chunk_size] = -0.5 * (const + (z**2).sum(dim=0))
    return out


def log_density(model: GaussianModel, features: Any, chunk_size: int = 65536) -> Any:
    """Log density of each feature row under the model, in nats:

    log N(x; μ, Σ) = -½ [D log 2π + log det Σ + (x - μ)ᵀ Σ⁻¹ (x - μ)].

    Args:
        model: from :func:`fit_gaussian`.
        features: ``[N, D]`` features of unlabeled images (D must match the model).
        chunk_size: rows per triangular solve.

    Returns:
        ``[N]`` float64 log densities: a numpy array for array input, a CPU tensor for tensor input.
    """
    x = _as_tensor(features, "features")
    if x.shape[1] != model.dim:
        raise ValueError(
            f"features: expected D = {model.dim} columns like the fitted model, got {x.shape[1]}"
        )
    if chunk_size < 1:
        raise ValueError(f"chunk_size: expected a positive row count, got {chunk_size}")
    scores = _log_density_tensor(model, x, chunk_size)
    return scores if torch.is_tensor(features) else scores.numpy()


def select_in_domain_with_scores(
    model: GaussianModel, features: Any, m: int, chunk_size: int = 65536
) -> tuple[Any, Any]:
    """The top ``m`` rows of ``features`` by log density, and their log densities.

    Returns:
        ``(indices [m] int64, log_densities [m] float64)``, highest density first; equal densities
        keep the lower index first. numpy for array input, tensors for tensor input.
    """
    scores = torch.as_tensor(log_density(model, features, chunk_size))
    n = scores.shape[0]
    if not 0 <= m <= n:
        raise ValueError(f"m: expected 0 <= m <= {n} (the number of candidate images), got {m}")
    order = torch.sort(-scores, stable=True).indices[:m]
    top = scores[order]
    if torch.is_tensor(features):
        return order, top
    return order.numpy(), top.numpy()


def select_in_domain(model: GaussianModel, features: Any, m: int, chunk_size: int = 65536) -> Any:
    """Indices ``[m]`` of the ``m`` most in-domain rows of ``features`` (highest log density first)."""
    return select_in_domain_with_scores(model, features, m, chunk_size)[0]
