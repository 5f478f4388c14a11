"""Genetic operators: pure functions over whole populations with an explicit Generator.

CGA genomes are sampled trajectories ``(P, N, 4)`` (the public convention; the report's
row h of (5) is column h here). Polynomial genomes are flat gene arrays ``(P, D)`` for
SBX and Gaussian mutation, and coefficient arrays ``(P, N_T, 4)`` for regularisation.

Pairs for crossover are consecutive individuals (0, 1), (2, 3), ...; with an odd
population the last individual passes through unchanged. Sample indices in the
report's formulas run i = 1..N.
"""

from __future__ import annotations

import numpy as np


def _bump_parameters(rng: np.random.Generator, shape: tuple[int, ...], samples: int) -> tuple[np.ndarray, np.ndarray]:
    """mu in [2, N] and sigma in [1, max(1, N/6)] per row, as (6), (7), (10), (13) draw them."""
    mu = rng.uniform(2.0, samples, shape)
    sigma = rng.uniform(1.0, max(1.0, samples / 6.0), shape)
    return mu, sigma


def _index(samples: int) -> np.ndarray:
    """The report's sample index i = 1..N, shaped to broadcast against ``(P, N, 4)``."""
    return np.arange(1, samples + 1, dtype=float)[None, :, None]


def _per_sample(x: np.ndarray, samples: int) -> np.ndarray:
    """``x`` ``(P, J)`` repeated for each sample: ``(P, N, J)``, contiguous. numpy broadcasts a ``(P, 1, J)``
    operand J values at a time (about 2x slower here, for the same numbers)."""
    return np.repeat(x, samples, axis=0).reshape(len(x), samples, x.shape[1])


def tanh_step(i: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """W = (1 + tanh((i - mu) / (2 sigma^2))) / 2, (7) and (10); mu, sigma ``(P, 4)``."""
    n = i.shape[-2]
    return 0.5 * (1.0 + np.tanh((i - _per_sample(mu, n)) / _per_sample(2.0 * sigma**2, n)))


def gaussian_bump(i: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """exp(-(i - mu)^2 / (2 sigma^2)), (6) and (13); mu, sigma ``(P, 4)``."""
    n = i.shape[-2]
    return np.exp(-((i - _per_sample(mu, n)) ** 2) / _per_sample(2.0 * sigma**2, n))


def repair(
    genome: np.ndarray, lower: np.ndarray, upper: np.ndarray, fixed: np.ndarray, values: np.ndarray
) -> np.ndarray:
    """Saturation (26) to the joint limits ``lower``, ``upper`` (rad, ``(4,)`` or per sample ``(N, 4)``), then
    the fixed entries restored.

    ``fixed`` ``(N, 4)`` bool marks entries that never change (the start sample, theta_1's
    final sample); ``values`` ``(N, 4)`` holds them.
    """
    # Each genome as one row of N x 4 values against bounds laid out as that row: numpy broadcasts a
    # (4,) array over (P, N, 4) four values at a time (2-3x slower, for the same numbers).
    samples, joints = genome.shape[-2:]
    size = samples * joints
    lo, hi = (b.reshape(-1) if b.size == size else np.tile(b, samples) for b in (lower, upper))  # (N, 4): a view
    # np.clip's loop is scalar; maximum and minimum are vectorised (2-4x faster). The bound goes second:
    # where the two compare equal (0.0 and -0.0) each returns its second operand, the bound, as np.clip
    # does, and a NaN passes through both (the test holds them to np.clip's bits).
    out = np.maximum(genome.reshape(-1, size), lo)
    np.minimum(out, hi, out=out)
    where = np.flatnonzero(fixed)
    out[:, where] = values.reshape(-1)[where]
    return out.reshape(genome.shape)


def cga_initialize(
    rng: np.random.Generator,
    population: int,
    start: np.ndarray,
    final: np.ndarray,
    free_final: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    samples: int,
    shape: str = "gauss",
) -> np.ndarray:
    """Smooth random curves from ``start`` ``(4,)``: (6) modified Gaussian or (7) tanh.

    Final angles of joints marked in ``free_final`` ``(4,)`` bool are drawn uniformly in
    the limits; the others end at ``final``. A in [-3|D|, 3|D|], D = final - start.
    Returns ``(P, N, 4)`` rad, before :func:`repair`.
    """
    joints = len(start)
    end = np.where(free_final, rng.uniform(lower, upper, (population, joints)), final)
    delta = end - start
    amplitude = rng.uniform(-3.0, 3.0, (population, joints)) * np.abs(delta)
    mu, sigma = _bump_parameters(rng, (population, joints), samples)
    i = _index(samples)
    if shape == "gauss":
        ramp = start + delta[:, None, :] * (i - 1.0) / (samples - 1.0)
        return ramp + amplitude[:, None, :] * gaussian_bump(i, mu, sigma)
    if shape == "tanh":
        return start + delta[:, None, :] * tanh_step(i, mu, sigma)
    raise ValueError(f"init must be 'gauss' or 'tanh', got {shape!r}")


def cga_crossover(rng: np.random.Generator, parents: np.ndarray, pci: float, pcc: float) -> np.ndarray:
    """(8)-(10): each pair crosses with ``pci``, each row of it with ``pcc``.

    Children C1 = W P1 + (1 - W) P2, C2 = (1 - W) P1 + W P2 with a tanh step W per row.
    """
    pop, samples, joints = parents.shape
    pairs = pop // 2
    a, b = parents[0 : 2 * pairs : 2], parents[1 : 2 * pairs : 2]
    crossing = (rng.random((pairs, 1)) < pci) & (rng.random((pairs, joints)) < pcc)
    mu, sigma = _bump_parameters(rng, (pairs, joints), samples)
    # W = 1 keeps each parent; the K rows that cross get their steps, computed as the joints of one
    # individual: each step's numbers are the same, and the rows that do not cross cost nothing.
    w = np.ones((pairs, samples, joints))
    pair, row = np.nonzero(crossing)
    w[pair, :, row] = tanh_step(_index(samples), mu[None, pair, row], sigma[None, pair, row])[0].T
    v = 1.0 - w
    children = np.empty_like(parents)
    children[2 * pairs :] = parents[2 * pairs :]  # an odd population's last individual
    first, second = children[0 : 2 * pairs : 2], children[1 : 2 * pairs : 2]
    np.multiply(w, a, out=first)  # each child written in place: W P1 + (1 - W) P2, (1 - W) P1 + W P2
    first += v * b
    np.multiply(v, a, out=second)
    second += w * b
    return children


def cga_mutate(rng: np.random.Generator, genome: np.ndarray, pmi: float, pmc: float) -> np.ndarray:
    """(11)-(13): an individual mutates with ``pmi``, each row with ``pmc``: C + alpha M.

    alpha in [-range(h), range(h)], range(h) = max - min of that row; M a Gaussian bump.
    """
    pop, samples, joints = genome.shape
    mutating = (rng.random((pop, 1)) < pmi) & (rng.random((pop, joints)) < pmc)
    factor = rng.uniform(-1.0, 1.0, (pop, joints))
    mu, sigma = _bump_parameters(rng, (pop, joints), samples)
    # only the mutating rows change (pmi x pmc of them: 1 in 20 at the defaults): elsewhere alpha is 0,
    # and C + 0 M is C to the bit
    who, row = np.nonzero(mutating)
    rows = genome[who, :, row]  # (K, N)
    alpha = factor[who, row] * (rows.max(axis=1) - rows.min(axis=1))
    bumps = gaussian_bump(_index(samples), mu[who, row, None], sigma[who, row, None])[..., 0]  # (K, N)
    out = genome.copy()
    out[who, :, row] = rows + alpha[:, None] * bumps
    return out


def sbx_crossover(rng: np.random.Generator, parents: np.ndarray, pci: float, pcc: float, eta: float) -> np.ndarray:
    """Simulated binary crossover (Deb & Agrawal) on genes ``(P, D)``, unbounded.

    Each pair crosses with ``pci``; each gene of a crossing pair with ``pcc``. With
    u ~ U(0, 1), beta = (2u)^(1/(eta+1)) for u <= 1/2, else (1/(2(1-u)))^(1/(eta+1));
    c1,2 = ((1 +- beta) x1 + (1 -+ beta) x2) / 2. Identical parents give themselves.
    """
    pop, genes = parents.shape
    pairs = pop // 2
    x1, x2 = parents[0 : 2 * pairs : 2], parents[1 : 2 * pairs : 2]
    crossing = (rng.random((pairs, 1)) < pci) & (rng.random((pairs, genes)) < pcc)
    u = rng.random((pairs, genes))
    beta = np.where(u <= 0.5, (2.0 * u) ** (1.0 / (eta + 1.0)), (0.5 / (1.0 - u)) ** (1.0 / (eta + 1.0)))
    beta = np.where(crossing, beta, 1.0)
    children = parents.copy()
    children[0 : 2 * pairs : 2] = 0.5 * ((1.0 + beta) * x1 + (1.0 - beta) * x2)
    children[1 : 2 * pairs : 2] = 0.5 * ((1.0 - beta) * x1 + (1.0 + beta) * x2)
    return children


def gaussian_mutation(rng: np.random.Generator, genes: np.ndarray, pmi: float, pmc: float, sigma: float) -> np.ndarray:
    """Add N(0, sigma^2) to each gene with ``pmc``, in individuals chosen with ``pmi``."""
    pop, n = genes.shape
    mutating = (rng.random((pop, 1)) < pmi) & (rng.random((pop, n)) < pmc)
    return genes + np.where(mutating, rng.normal(0.0, sigma, (pop, n)), 0.0)


def regularize(
    coefficients: np.ndarray, start: np.ndarray, basis: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """(31)-(32): scale each joint's coefficients so its curve stays within the limits.

    ``coefficients`` ``(P, N_T, 4)`` are a_h1..a_hNT; ``basis`` ``(N, N_T)`` holds t_i^m
    (m = 1..N_T) at the sample times; ``start`` ``(4,)`` is theta_h(0). Per joint the
    smallest alpha_h(i) over the samples scales a_hm; in-limit curves are left alone.
    """
    offset = basis @ coefficients  # theta_h(i) - theta_h(0), (P, N, 4)
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = np.where(
            start + offset > upper,
            (upper - start) / offset,
            np.where(start + offset < lower, (lower - start) / offset, 1.0),
        )
    scale = alpha.min(axis=1)  # (P, 4)
    return coefficients * scale[:, None, :]
